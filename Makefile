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

# `make bench`: the default sweep at 256 px. First the references it needs (cached; each one's
# predicted time said before it starts, the path tracer capped at --reference-minutes), then
# the run, budgeted to stay under 20 minutes with them cached (README "Speed against accuracy").
# Its equal-error study is smoke's (Cycles 16/64/256 spp with one bounce are most of it); the
# table for every scene is `cli.py bench --equal-error-only` (docs/benchmark/equal_error*.md).
BENCH_REFS := --reference-minutes 10 --equal-error-scenes smoke
bench: setup
	$(PY) cli.py bench --references-only $(BENCH_REFS)
	$(PY) cli.py bench $(BENCH_REFS) --repeats 3 --budget-minutes 11 --sky-budget-minutes 1.5 --sky-tables reduced medium \
		--equal-error-methods raymarch analytic shadowmap --equal-error-numpy-seconds 0 \
		--json out/bench/bench.json --chart out/bench/chart.png --report out/bench/report.md

zip: setup
	$(PY) tools/build_zip.py --out dist

lint: setup
	.venv/bin/ruff check .

clean:
	rm -rf out dist .pytest_cache
