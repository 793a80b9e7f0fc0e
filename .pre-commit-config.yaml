# pre-commit hooks for contributors (`pip install pre-commit && pre-commit install`): the same
# ruff as .venv (the rev matches requirements-dev.txt's pin, test/test_package.py checks it) and
# the YAML and XML checks (config/, the bags' metadata, package.xml). CI does not run them:
# it runs scripts/test.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v6.0.0
    hooks:
      - id: check-yaml
      - id: check-xml
