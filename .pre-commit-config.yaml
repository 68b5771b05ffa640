# Lint hooks (settings in setup.cfg), pinned like setup.py's `dev` extra.
#   pip install -e ".[dev]" && pre-commit install
exclude: ^(data|work_dirs|build)/
repos:
  - repo: https://github.com/PyCQA/flake8
    rev: 7.3.0
    hooks:
      - id: flake8
  - repo: https://github.com/PyCQA/isort
    rev: 6.0.1
    hooks:
      - id: isort
  - repo: https://github.com/google/yapf
    rev: v0.43.0
    hooks:
      - id: yapf
        # yapf reads the [yapf] section of setup.cfg
