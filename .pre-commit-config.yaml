# The same checks as .ci/run, before each commit: `pip install -e ".[dev]" pre-commit`,
# then `pre-commit install`. Local hooks use the ruff and mypy of the dev environment, so the
# versions (and the configuration in pyproject.toml) are the ones CI uses.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (pyflakes, pycodestyle, isort, numpy docstrings, C901 <= 15, naming)
        entry: ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy mpc_muscle
        entry: mypy mpc_muscle
        language: system
        types: [python]
        pass_filenames: false
      - id: architecture
        name: layers, private names, module size, import without matplotlib
        entry: python -m pytest -q tests/test_architecture.py
        language: system
        types: [python]
        pass_filenames: false
