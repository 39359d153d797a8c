# The C firmware: host builds, the Cortex-M4F cross build, the sanitizer test and the fuzzer.
# Called by the top-level Makefile (make firmware); OUT is where everything is written.
OUT     ?= ../out/firmware
CC      ?= cc
CROSS   ?= arm-none-eabi-
CFLAGS_STRICT := -std=c99 -Wall -Wextra -Wdouble-promotion -Werror -pedantic -ffp-contract=off
M4F     := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CORE    := edubal_fw.c edubal_math.c edubal_app.c edubal_link.c
HEADERS := edubal_fw.h edubal_math.h edubal_app.h edubal_hal.h edubal_link.h edubal_protocol.h

.PHONY: all host cross test fuzz clean

all: host cross test

# The software-in-the-loop libraries (what edubal_drake.systems.c_firmware builds on demand).
host: $(OUT)/libedubal_fw_float.so $(OUT)/libedubal_fw_double.so
$(OUT)/libedubal_fw_float.so: $(CORE) sil/edubal_sil.c $(HEADERS)
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS_STRICT) -O2 -fPIC -shared -o $@ $(CORE) sil/edubal_sil.c -lm
$(OUT)/libedubal_fw_double.so: $(CORE) sil/edubal_sil.c $(HEADERS)
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS_STRICT) -DEDUBAL_REAL=double -O2 -fPIC -shared -o $@ $(CORE) sil/edubal_sil.c -lm

# The core for a Cortex-M4F (single-precision FPU), the stand-in for the robot's C2000: it must
# compile without a warning and call no double-precision routine (__aeabi_d*).
cross: $(OUT)/edubal_fw_m4f.a $(OUT)/edubal_pil.elf
M4F_OBJ := $(CORE:%.c=$(OUT)/m4f/%.o)
$(OUT)/m4f/%.o: %.c $(HEADERS)
	@mkdir -p $(OUT)/m4f
	$(CROSS)gcc $(CFLAGS_STRICT) -O2 $(M4F) -ffunction-sections -c $< -o $@
$(OUT)/edubal_fw_m4f.a: $(M4F_OBJ)
	@! $(CROSS)nm $(M4F_OBJ) | grep -E '__aeabi_d|__aeabi_[fi]2d' \
	  || { echo "the M4F build calls double-precision routines"; exit 1; }
	$(CROSS)ar rcs $@ $(M4F_OBJ)
	$(CROSS)size $(M4F_OBJ)

# The processor-in-the-loop image for QEMU's mps2-an386 (pil/edubal_pil.c; what
# edubal_drake.hardware.pil builds on demand, checked here to link).
$(OUT)/edubal_pil.elf: $(CORE) pil/edubal_pil.c pil/startup_m4.s pil/mps2_an386.ld $(HEADERS)
	$(CROSS)gcc $(CFLAGS_STRICT) -O2 $(M4F) -ffunction-sections -nostartfiles \
	  -T pil/mps2_an386.ld -Wl,--gc-sections --specs=nano.specs --specs=nosys.specs \
	  -o $@ pil/startup_m4.s $(CORE) pil/edubal_pil.c -lm

# Hostile inputs under AddressSanitizer and UndefinedBehaviorSanitizer, float and double.
test: $(OUT)/test_fw_float $(OUT)/test_fw_double
	$(OUT)/test_fw_float
	$(OUT)/test_fw_double
SAN := -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
$(OUT)/test_fw_float: $(CORE) tests/test_fw.c $(HEADERS)
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS_STRICT) $(SAN) -o $@ $(CORE) tests/test_fw.c -lm
$(OUT)/test_fw_double: $(CORE) tests/test_fw.c $(HEADERS)
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS_STRICT) -DEDUBAL_REAL=double $(SAN) -o $@ $(CORE) tests/test_fw.c -lm

# Coverage-guided fuzzing with clang's libFuzzer: FUZZ_RUNS inputs of up to 4000 bytes (about
# 45 ticks each) from the first run on, bounded; its log in OUT/fuzz.log, shown on a failure.
FUZZ_RUNS ?= 20000
fuzz:
	@mkdir -p $(OUT)
	clang -std=c99 -Wall -Wextra -Werror -g -O1 -DEDUBAL_LIBFUZZER \
	  -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	  -o $(OUT)/fuzz_fw $(CORE) tests/test_fw.c -lm
	@$(OUT)/fuzz_fw -runs=$(FUZZ_RUNS) -seed=1 -max_len=4000 -len_control=0 \
	  -artifact_prefix=$(OUT)/ > $(OUT)/fuzz.log 2>&1 \
	  && tail -n 1 $(OUT)/fuzz.log | sed 's/^/fuzz_fw: /' \
	  || { cat $(OUT)/fuzz.log; echo "fuzz_fw: a failing input is in $(OUT)/"; exit 1; }

clean:
	rm -rf $(OUT)
