# pre-commit install   (then ruff runs on every commit; CI runs the same checks: .ci/run)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v6.0.0
    hooks:
      - id: check-added-large-files
        args: [--maxkb=4096]
      - id: end-of-file-fixer
        exclude: ^results/
      - id: trailing-whitespace
        exclude: ^results/
