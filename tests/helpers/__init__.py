"""Helpers shared by the test modules: waiting on counted events (:mod:`helpers.wait`), the
checkout's paths (:mod:`helpers.paths`) and the /proc process walkers (:mod:`helpers.procs`).
Also :mod:`helpers.ros` (an rclpy node on a context of its own) and :mod:`helpers.bags`.
Importable as ``helpers`` because pytest puts ``tests/`` (the conftest's folder) on sys.path."""
