"""The `python -m tools.sim` verbs, one module each (`add_arguments`, `main`; see payload/verbs.py)."""
