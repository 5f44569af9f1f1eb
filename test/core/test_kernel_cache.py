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


def _package_copy(root: Path) -> Path:
    """An empty copy of maryland_sim/model's package chain under `root`; its plant.py path."""
    model = root / "maryland_sim" / "model"
    model.mkdir(parents=True)
    for folder in (root / "maryland_sim", model):
        (folder / "__init__.py").write_text("")
    (model / "plant.py").write_text("")
    return model / "plant.py"


def test_a_kernels_cache_entry_is_named_by_its_place_in_the_package_not_by_the_install(tmp_path):
    """The same sources installed elsewhere (a colcon workspace's copy) share the checkout's
    compiled kernels: the cache subfolder is the source's folder inside the package."""
    from maryland_control.kernel_cache import package_subpath

    one, other = _package_copy(tmp_path / "a"), _package_copy(tmp_path / "b" / "install")
    assert package_subpath(str(one)) == package_subpath(str(other)) == "maryland_sim_model"
    assert package_subpath(str(ROOT / "maryland_control" / "fuzzy.py")) == "maryland_control"
    loose = tmp_path / "loose.py"                     # not in a package of the rig: numba's own
    loose.write_text("")
    assert package_subpath(str(loose)) is None


def test_the_rigs_kernels_are_placed_by_the_package_locator():
    import numba

    from maryland_control import kernel_cache
    from maryland_sim.model.plant import step_lanes

    assert numba.config.CACHE_LOCATOR_CLASSES.split(",")[0] == \
        "maryland_control.kernel_cache.PackageCacheLocator"
    locator = step_lanes._cache._impl.locator
    assert type(locator) is kernel_cache.PackageCacheLocator
    assert Path(locator.get_cache_path()) == kernel_cache.CACHE_DIR / "maryland_sim_model"
