# pre-commit install: the same checks .ci/run makes, on every commit (the versions the lint extra pins).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy stess_torch
        entry: mypy
        language: system
        pass_filenames: false
        files: ^stess_torch/
