# The project's own hooks (`pre-commit install`): what `make lint` runs in CI, on the files a commit changes.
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
        name: mypy (bop/, generator's pure-Python parts)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: import-contracts
        name: import-linter contracts
        entry: lint-imports
        language: system
        pass_filenames: false
        types: [python]
