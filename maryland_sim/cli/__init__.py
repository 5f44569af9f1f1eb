"""The `maryland` command line, on top of every other layer (`main` is the entry point)."""
