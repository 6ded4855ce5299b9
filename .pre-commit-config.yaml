# The gates .ci/run applies, before each commit: `pip install -e '.[dev]' && pre-commit install`.
# Local hooks run the ruff and mypy the test extra pins, so a commit is checked as CI checks it.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy offline stream
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
