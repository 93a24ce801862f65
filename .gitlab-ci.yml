# GitLab CI: build and test, run the paper's evaluation headless, keep results/ and gate on the committed
# baseline (docs/evaluation.md, "Baseline gate"). tests/test_baseline_gate.cpp parses this file and runs the
# same gate command; keep its script lines in step with .github/workflows/ci.yml.
stages:
  - test
build-test-run:
  stage: test
  image: debian:12
  before_script:
    - apt-get update && apt-get install -y --no-install-recommends sudo make
  script:
    - make test
    - make run
    - build/bin/aero2-eval --config configs/sim.yaml --compare results/summary.json --baseline tests/data/baseline/summary.json --out results
  artifacts:
    when: always
    paths:
      - results/
