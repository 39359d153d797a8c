# edubal-drake: `make verify` (the main job) and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: venv lint test test-slow verify docs paper figures servo scenarios screenshot chromium ffmpeg robust controllers course roa limit-cycles bench clean firmware firmware-tools firmware-float32 firmware-export firmware-cost

venv: $(STAMP)

# Idempotent: re-installs only when pyproject.toml changes.
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

lint: venv
	$(VENV)/bin/ruff check edubal_drake tests analysis benchmarks tools

# ffmpeg (Debian's package) encodes the .mp4 videos of `edubal simulate --video`; .gif needs
# only Pillow.
ffmpeg:
	@command -v ffmpeg >/dev/null 2>&1 || { \
	  echo "installing ffmpeg (Debian package)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null; }

# The C firmware (firmware/, docs/firmware.md): Debian's cross compiler for the Cortex-M4F
# build and clang for the libFuzzer target, installed when missing.
firmware-tools:
	@command -v arm-none-eabi-gcc >/dev/null 2>&1 && command -v clang >/dev/null 2>&1 \
	  && command -v qemu-system-arm >/dev/null 2>&1 || { \
	  echo "installing gcc-arm-none-eabi, libnewlib-arm-none-eabi, clang and qemu-system-arm (Debian packages)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    gcc-arm-none-eabi libnewlib-arm-none-eabi clang qemu-system-arm >/dev/null; }

# Host builds (float and double), the cross build, the sanitizer test, a bounded fuzzing run.
firmware: firmware-tools
	$(MAKE) -C firmware all fuzz OUT=$(abspath $(OUT))/firmware

# Wall-clock tests (the emulator over loopback) run alone after the parallel part.
test: venv lint ffmpeg chromium firmware
	$(PY) -m pytest -n 2 -m 'not slow and not realtime'
	$(PY) -m pytest -m 'realtime and not slow'

# Seed sweeps and other long studies (about 2 minutes on 2 cores); CI runs them too.
test-slow: venv
	$(PY) -m pytest -n 2 -m slow

# The API reference from the numpydoc docstrings (pdoc): out/api/index.html.
docs: venv
	$(PY) tools/docs_numbers.py --check
	$(PY) tools/api_docs.py --out $(OUT)/api

paper: venv
	$(VENV)/bin/edubal paper --out $(OUT)

figures: venv
	MPLBACKEND=Agg $(PY) analysis/paper_figures.py --out $(OUT)

scenarios: venv
	MPLBACKEND=Agg $(PY) analysis/run_scenarios.py --out $(OUT)

# Headless Chromium (Debian's package) renders a Meshcat recording for the screenshot check.
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing chromium (Debian package)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

screenshot: venv chromium
	MPLBACKEND=Agg $(PY) analysis/screenshot_recording.py --out $(OUT)

# The robustness verification of the paper's controllers (edubal verify), reports in out/verify.
# On the paper's own model they pass; as the firmware runs them they fail their margin
# requirements (the finding, docs/verification.md): exit 1 is the expected verdict there,
# anything else (exit 2: bad input, or a crash) fails the target.
robust: venv
	@mkdir -p $(OUT)
	MPLBACKEND=Agg $(VENV)/bin/edubal verify examples/specs/paper_lqr4_ideal.yaml --out $(OUT)/verify
	@for s in paper_lqr4 paper_siso; do \
	  MPLBACKEND=Agg $(VENV)/bin/edubal verify examples/specs/$$s.yaml --out $(OUT)/verify \
	    > $(OUT)/verify-$$s.log 2>&1; rc=$$?; cat $(OUT)/verify-$$s.log; \
	  { test $$rc -eq 1 && tail -n 1 $(OUT)/verify-$$s.log | grep -qx FAIL \
	    && ! grep -q Traceback $(OUT)/verify-$$s.log; } \
	    || { echo "$$s: expected the verdict FAIL (exit 1), got exit $$rc"; exit 1; }; done

# One controller of every type (examples/specs/*.yaml from examples/controllers/): each must
# pass on both models; its *_broken.yaml variant must fail (exit 1, not 2: bad input or a crash).
CONTROLLER_SPECS := lqr_weights state_feedback lqi_state_space lead_transfer_function pid hinf_mixsyn \
                    lqg_observer python_filtered_rate
# The example course (examples/course): every hand-in verified as a TA's CI does, the class
# summary in out/course/summary; exit 2 expected (max's spec is malformed), nothing else.
course: venv
	@mkdir -p $(OUT)
	cd examples/course && MPLBACKEND=Agg EDUBAL_PROGRESS=0 $(abspath $(VENV))/bin/edubal verify students \
	  --base course.yaml --out $(abspath $(OUT))/course/verify --summary $(abspath $(OUT))/course/summary; \
	  rc=$$?; test $$rc -eq 2 || { echo "course: expected exit 2 (one bad spec), got $$rc"; exit 1; }

controllers: venv
	@mkdir -p $(OUT)
	@for s in $(CONTROLLER_SPECS); do \
	  MPLBACKEND=Agg $(VENV)/bin/edubal verify examples/specs/$$s.yaml --out $(OUT)/verify \
	    > $(OUT)/verify-$$s.log || { echo "$$s: expected a pass"; cat $(OUT)/verify-$$s.log; exit 1; }; \
	  MPLBACKEND=Agg $(VENV)/bin/edubal verify examples/specs/$${s}_broken.yaml --out $(OUT)/verify \
	    > $(OUT)/verify-$${s}_broken.log 2>&1; rc=$$?; \
	  { test $$rc -eq 1 && tail -n 1 $(OUT)/verify-$${s}_broken.log | grep -qx FAIL \
	    && ! grep -q Traceback $(OUT)/verify-$${s}_broken.log; } \
	    || { echo "$${s}_broken: expected a verdict FAIL (exit 1), got exit $$rc"; \
	         cat $(OUT)/verify-$${s}_broken.log; exit 1; }; \
	  echo "$$s: passes; $${s}_broken: fails"; done

# The certified region of attraction of the paper's LQR against simulation -> out/roa_slices.png.
roa: venv
	MPLBACKEND=Agg $(PY) analysis/region_of_attraction.py --out $(OUT)

# Backlash limit cycles of the PI loop: describing function against hybrid simulation.
limit-cycles: venv
	MPLBACKEND=Agg $(PY) analysis/backlash_limit_cycles.py --out $(OUT)

# The firmware's wheel-speed servo against the paper's first-order servo -> out/servo_step.png.
servo: venv
	MPLBACKEND=Agg $(PY) analysis/servo_step.py --out $(OUT)

# What float32 costs: the C firmware in float32 beside double -> out/firmware_float32.md.
firmware-float32: venv
	MPLBACKEND=Agg $(PY) analysis/firmware_float32.py --out $(OUT)

# The chain design -> verify -> export -> run: one example exported as C, built by its own
# Makefile (host and Cortex-M4F), replayed bit for bit in the emulator's build and in QEMU.
# Then that export's own build on the emulated robot, served over the link to edubal run, which
# must name it (what is checked here: the export runs and reports its hash; how well it balances
# under the machine's load is the real-time tests' subject).
EXPORT_KEY := make-verify-key-0123456789
firmware-export: venv firmware-tools
	rm -rf $(OUT)/export/paper-lqr4
	$(PY) -m edubal_drake firmware examples/specs/paper_lqr4.yaml --out $(OUT)/export/paper-lqr4
	$(PY) -m edubal_drake emulate --spec examples/specs/paper_lqr4.yaml \
	  --exported $(OUT)/export/paper-lqr4 --bind 127.0.0.1:9759 --duration 5 --wait 60 \
	  --key $(EXPORT_KEY) > $(OUT)/export/emulate.log 2>&1 & emulator=$$!; \
	$(PY) -m edubal_drake run --robot 127.0.0.1:9759 --key $(EXPORT_KEY) --duration 2 \
	  --connect-timeout 60 --spec examples/specs/paper_lqr4.yaml > $(OUT)/export/run.log; \
	status=$$?; wait $$emulator; emulated=$$?; cat $(OUT)/export/run.log $(OUT)/export/emulate.log; \
	echo "edubal run exited $$status (its real-time verdicts are the real-time tests' subject)"; \
	grep -q "runs the controller of examples/specs/paper_lqr4.yaml" $(OUT)/export/run.log \
	  && test $$emulated -eq 0

# Processor in the loop: every example on the Cortex-M4F in QEMU, bit-exact, instructions a tick.
firmware-cost: venv firmware-tools
	$(PY) analysis/firmware_cost.py --out $(OUT)

verify: paper figures servo scenarios screenshot robust controllers course roa limit-cycles firmware-float32 firmware-export firmware-cost

bench: venv
	$(PY) benchmarks/run.py

clean:
	rm -rf $(OUT) .pytest_cache build *.egg-info
