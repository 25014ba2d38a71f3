"""Helpers shared by the test modules: waiting on counted events (:mod:`helpers.wait`), the
checkout's paths (:mod:`helpers.paths`) and the /proc process walkers (:mod:`helpers.procs`).
Importable as ``helpers`` because pytest puts ``tests/`` (the conftest's folder) on sys.path."""
