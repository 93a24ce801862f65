# GitHub Actions: build and test, run the paper's evaluation headless, keep results/ and gate on the committed
# baseline (docs/evaluation.md, "Baseline gate"). tests/test_baseline_gate.cpp parses this file and runs the
# same gate command; keep its `run:` lines in step with .gitlab-ci.yml.
name: ci
on:
  push:
  pull_request:
jobs:
  build-test-run:
    runs-on: ubuntu-latest
    container: debian:12
    steps:
      - uses: actions/checkout@v4
      - name: dependencies
        run: apt-get update && apt-get install -y --no-install-recommends sudo make
      - name: make test
        run: make test
      - name: make run
        run: make run
      - name: gate on the baseline
        run: build/bin/aero2-eval --config configs/sim.yaml --compare results/summary.json --baseline tests/data/baseline/summary.json --out results
      - name: keep results
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: results
          path: results/
