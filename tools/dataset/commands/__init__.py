"""The `python -m tools.dataset` verbs, one module each (`add_arguments`, `main`; see payload/verbs.py)."""
