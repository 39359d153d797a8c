# GitLab CI for a course repository laid out as this folder (course.yaml, students/NAME/):
# copy to .gitlab-ci.yml. Every push verifies every student's spec against the course's
# requirements; the summary and the reports are the job's artifacts, the JUnit file its test
# report (one suite per student). The job fails when a controller fails or a spec is bad.
verify:
  image: python:3.11
  variables:
    MPLBACKEND: Agg
    # edubal-drake is not on the package index: where the course gets it, e.g. a wheel kept
    # in the course repository or "edubal-drake @ git+https://<its repository>"
    EDUBAL_PACKAGE: wheels/edubal_drake-0.1.0-py3-none-any.whl
  script:
    - pip install "$EDUBAL_PACKAGE"
    - edubal verify students --base course.yaml --out out/verify --summary out/summary
  artifacts:
    when: always
    paths:
      - out/
    reports:
      junit: out/summary/junit.xml
