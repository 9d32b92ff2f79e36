# Two commands on a fresh machine: `make demo` (the demo gallery) and `make test`.
# Both run `make setup` first (idempotent: .venv with Python 3.13 and pinned packages).
PY := .venv/bin/python
PYTEST_ARGS ?=

.PHONY: setup demo test test-slow bench zip lint clean

setup:
	@bash tools/setup.sh

demo: setup
	$(PY) cli.py demo --out out/demo --compare

test: setup
	bash tools/run_tests.sh -m "not slow" $(PYTEST_ARGS)

test-slow: setup
	bash tools/run_tests.sh -m slow $(PYTEST_ARGS)

bench: setup
	$(PY) cli.py bench --repeats 3 --budget-minutes 13 --sky-budget-minutes 2 \
		--equal-error-methods raymarch analytic shadowmap --equal-error-scenes smoke cloud fog_point smoke_detail shafts \
		--json out/bench/bench.json --chart out/bench/chart.png --report out/bench/report.md

zip: setup
	$(PY) tools/build_zip.py --out dist

lint: setup
	.venv/bin/ruff check .

clean:
	rm -rf out dist .pytest_cache
