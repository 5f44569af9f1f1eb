"""numba's on-disk cache is keyed on every kernel source (`maryland_control.kernel_cache`)."""

from pathlib import Path

from maryland_control.kernel_cache import KERNEL_FILES, kernel_digest

ROOT = Path(__file__).resolve().parents[2]


def test_every_module_with_a_compiled_kernel_keys_the_cache():
    """The closed loop inlines kernels across modules, and numba checks only a kernel's own
    file: a module with a kernel left out of KERNEL_FILES would let an edit of it load stale
    machine code of the kernels that inline it."""
    compiled = {p.resolve() for package in ("maryland_sim", "maryland_control")
                for p in (ROOT / package).rglob("*.py") if "@njit" in p.read_text()}
    listed = {Path(f).resolve() for f in KERNEL_FILES}
    assert compiled, "no compiled kernel found: the scan looks in the wrong place"
    assert sorted(map(str, compiled - listed)) == []
    assert all(f.is_file() for f in listed)


def test_the_digest_changes_with_a_kernel_source(tmp_path, monkeypatch):
    from maryland_control import kernel_cache

    files = [tmp_path / "a.py", tmp_path / "b.py"]
    for f in files:
        f.write_text("x = 1\n")
    monkeypatch.setattr(kernel_cache, "KERNEL_FILES", tuple(files))
    before = kernel_digest()
    files[1].write_text("x = 2\n")
    assert kernel_digest() != before
