# The two commands of README: `make demo` and `make test`. Each makes and uses .venv.
.PHONY: demo test lint
demo:
	scripts/venv.sh
	.venv/bin/scanseg demo

test:
	scripts/venv.sh test
	.venv/bin/python -m pytest -q -m "not slow"

lint:
	scripts/venv.sh test
	.venv/bin/ruff check .
