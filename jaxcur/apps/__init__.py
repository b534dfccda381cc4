"""The entry points: each module's `main` is a console script (`jaxcur-<name>`, pyproject.toml)
and `python experiments/<name>.py` from a checkout."""
