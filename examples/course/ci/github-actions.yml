# GitHub Actions for a course repository laid out as this folder (course.yaml, students/NAME/):
# copy to .github/workflows/verify.yml. Every push verifies every student's spec against the
# course's requirements; the summary, the reports and the JUnit file (one test suite per
# student) are the run's artifact. The job fails (exit 1) when a controller fails, (exit 2)
# when a spec is bad.
name: verify
on: [push, pull_request]
env:
  # edubal-drake is not on the package index: where the course gets it, e.g. a wheel kept in
  # the course repository (wheels/edubal_drake-0.1.0-py3-none-any.whl) or
  # "edubal-drake @ git+https://<its repository>"
  EDUBAL_PACKAGE: wheels/edubal_drake-0.1.0-py3-none-any.whl
jobs:
  verify:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: pip install "$EDUBAL_PACKAGE"
      - run: edubal verify students --base course.yaml --out out/verify --summary out/summary
        env:
          MPLBACKEND: Agg
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: verification
          path: out/
