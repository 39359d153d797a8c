# GitHub Actions for a course repository laid out as this folder (course.yaml, students/NAME/):
# copy to .github/workflows/verify.yml. Every push verifies every student's spec against the
# course's requirements; the summary and the reports are the run's artifact, the JUnit file
# its test report. The job fails (exit 1) when a controller fails, (exit 2) when a spec is bad.
name: verify
on: [push, pull_request]
jobs:
  verify:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: pip install edubal-drake
      - run: edubal verify students --base course.yaml --out out/verify --summary out/summary
        env:
          MPLBACKEND: Agg
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: verification
          path: out/
