# scanparse - one plain Makefile. Targets: all (default), test, test-asan, bench, models,
# eval, install, uninstall, clean. Parallel-safe: every rule writes only its own target,
# and objects of different build flavours live in different folders under build/.

BUILD      ?= build
PREFIX     ?= /usr/local
DESTDIR    ?=
CC         ?= gcc
OPT        ?= -O2
SAN_FLAGS  ?=

PKG_CFLAGS := -I/usr/include/cjson -I/usr/include/x86_64-linux-gnu/openblas-pthread
PKG_LIBS   := -lcjson -lopenblas

CFLAGS   += -std=c11 $(OPT) -g -Wall -Wextra -Werror -fopenmp -D_POSIX_C_SOURCE=200809L -fno-math-errno \
            -Icore -Iproto -Itools/lib $(PKG_CFLAGS) $(SAN_FLAGS)
LDFLAGS  += -fopenmp $(SAN_FLAGS)
LDLIBS   += $(PKG_LIBS) -lm
SERVICE_LIBS := -lzmq -lev -lsystemd -lpthread

CORE_SRC  := $(sort $(wildcard core/*.c))
TEST_SRC  := $(sort $(wildcard tests/*.c))
BENCH_SRC := $(sort $(wildcard bench/*.c))
TOOL_SRC  := $(sort $(wildcard tools/*.c))
GEN_SRC   := $(sort $(wildcard tools/gen/*.c))
TLIB_SRC  := $(sort $(wildcard tools/lib/*.c))
PROTO_SRC := $(sort $(wildcard proto/*.c))
DAEMON_SRC := $(sort $(wildcard daemon/*.c))
CLIENT_SRC := $(sort $(wildcard client/*.c))
BROKER_SRC := $(sort $(wildcard broker/*.c))

CORE_OBJ  := $(CORE_SRC:%.c=$(BUILD)/%.o)
TEST_OBJ  := $(TEST_SRC:%.c=$(BUILD)/%.o)
BENCH_BIN := $(BENCH_SRC:bench/%.c=$(BUILD)/bench/%)
TOOL_BIN  := $(TOOL_SRC:tools/%.c=$(BUILD)/tools/%)
GEN_OBJ   := $(GEN_SRC:%.c=$(BUILD)/%.o)
TLIB_OBJ  := $(TLIB_SRC:%.c=$(BUILD)/%.o)
TLIB      := $(BUILD)/libsptools.a
PROTO_OBJ := $(PROTO_SRC:%.c=$(BUILD)/%.o)
DAEMON_OBJ := $(DAEMON_SRC:%.c=$(BUILD)/%.o)
CLIENT_OBJ := $(CLIENT_SRC:%.c=$(BUILD)/%.o)
BROKER_OBJ := $(BROKER_SRC:%.c=$(BUILD)/%.o)

# Multi-file programs: each folder links into one binary, built only when it has sources.
GEN_BIN    := $(if $(GEN_SRC),$(BUILD)/tools/scanparse-gen)
PROTO_LIB  := $(if $(PROTO_SRC),$(BUILD)/libscanproto.a)
DAEMON_BIN := $(if $(DAEMON_SRC),$(BUILD)/daemon/scanparsed)
CLIENT_BIN := $(if $(CLIENT_SRC),$(BUILD)/client/scanparse)
BROKER_BIN := $(if $(BROKER_SRC),$(BUILD)/broker/scanparse-broker)

LIB        := $(BUILD)/libscanparse.a
TEST_BIN   := $(BUILD)/tests/run_tests

.SECONDARY:

.PHONY: all test test-asan bench models eval collection install uninstall clean

all: $(LIB) $(TEST_BIN) $(BENCH_BIN) $(TOOL_BIN) $(GEN_BIN) $(PROTO_LIB) $(DAEMON_BIN) $(CLIENT_BIN) \
     $(BROKER_BIN)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@

# The energy kernel is the hot loop: -O3 lets gcc vectorise it (-O2's cost model does not).
$(BUILD)/core/energy.o: OPT = -O3

$(LIB): $(CORE_OBJ)
	@mkdir -p $(dir $@)
	rm -f $@
	ar rcs $@ $^

$(TEST_BIN): $(TEST_OBJ) $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(TEST_OBJ) $(PROTO_LIB) $(LIB) $(LDLIBS) -o $@

$(BUILD)/bench/%: $(BUILD)/bench/%.o $(LIB)
	$(CC) $(LDFLAGS) $< $(LIB) $(LDLIBS) -o $@

# The load generator talks to a real daemon through the client library.
$(BUILD)/bench/bench_daemon: $(BUILD)/bench/bench_daemon.o $(PROTO_LIB) $(LIB) | $(DAEMON_BIN) $(BROKER_BIN)
	$(CC) $(LDFLAGS) $< $(PROTO_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

# Code shared by the offline tools (progress lines, ...): printing lives here, not in core/.
$(TLIB): $(TLIB_OBJ)
	@mkdir -p $(dir $@)
	rm -f $@
	ar rcs $@ $^

$(BUILD)/tools/%: $(BUILD)/tools/%.o $(TLIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(TLIB) $(LIB) $(LDLIBS) -o $@

$(BUILD)/tools/scanparse-gen: $(GEN_OBJ) $(TLIB) $(LIB)
	$(CC) $(LDFLAGS) $(GEN_OBJ) $(TLIB) $(LIB) $(LDLIBS) -o $@

$(BUILD)/libscanproto.a: $(PROTO_OBJ)
	@mkdir -p $(dir $@)
	rm -f $@
	ar rcs $@ $^

$(BUILD)/daemon/scanparsed: $(DAEMON_OBJ) $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(DAEMON_OBJ) $(PROTO_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

# The broker logs the way the daemon does, with the daemon's log module.
$(BROKER_OBJ): CFLAGS += -Idaemon
$(BUILD)/broker/scanparse-broker: $(BROKER_OBJ) $(BUILD)/daemon/log.o
	$(CC) $(LDFLAGS) $^ $(SERVICE_LIBS) -o $@

$(BUILD)/client/scanparse: $(CLIENT_OBJ) $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(CLIENT_OBJ) $(PROTO_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

# The generator's and the models path's tests run the tools of their own build folder.
$(TEST_BIN): | $(GEN_BIN) $(TOOL_BIN)

# Tests run from the repository root so that models/ and tests/data/ resolve.
test: $(TEST_BIN)
	$(TEST_BIN)

# The same tests under AddressSanitizer and UBSan, in their own build folder. The
# statistical tests run fewer cases there (SP_TEST_QUICK), with the same assertions.
test-asan:
	$(MAKE) BUILD=build/asan OPT=-O1 \
	    SAN_FLAGS="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all" \
	    build/asan/tests/run_tests
	SP_TEST_QUICK=1 ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
	    build/asan/tests/run_tests

# --- models and evaluation ------------------------------------------------------------
# The default collection is procedural: regenerated from the seed whenever it is needed
# (build/collection), never committed. COLLECTION=DIR uses a user's own folder instead
# (DIR/<family>/<mesh>.{obj,off,ply}, or a collection.json). PER_FAMILY sets its size.
SEED       ?= 2018
PER_FAMILY ?= 200
GEN_DIR    := $(BUILD)/collection
COLLECTION ?= $(GEN_DIR)

$(GEN_DIR)/collection.json: $(BUILD)/tools/scanparse-gen
	$(BUILD)/tools/scanparse-gen --out $(GEN_DIR) --per-family $(PER_FAMILY) --seed $(SEED) \
	    --format ply --contact-sheet models/collection/contact_sheet.png

collection: $(GEN_DIR)/collection.json

# Fitting and clustering (minutes), then virtual scans and the classifier (about 20-40
# minutes on 2 cores). Each step shows progress; buildmodels and train resume when
# interrupted (a partial database, a checkpoint), and all are deterministic from SEED.
EPOCHS ?= 10
models: $(BUILD)/tools/buildmodels $(BUILD)/tools/makescans $(BUILD)/tools/train \
        $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	$(BUILD)/tools/buildmodels --collection $(COLLECTION) --out models/clusters.db --seed $(SEED)
	@mkdir -p $(BUILD)/scans reports
	$(BUILD)/tools/makescans --db models/clusters.db --collection $(COLLECTION) \
	    --out $(BUILD)/scans/dataset.bin --seed $(SEED)
	rm -f $(BUILD)/scans/train.ckpt
	$(BUILD)/tools/train --data $(BUILD)/scans/dataset.bin --db models/clusters.db \
	    --out models/net.weights --checkpoint $(BUILD)/scans/train.ckpt --epochs $(EPOCHS) \
	    --seed $(SEED) --report reports/classifier.json

# From the committed models, never rebuilding them (the held-out scans are regenerated
# from the seed): about 10 minutes on 2 cores.
eval: $(BUILD)/tools/evalcollection $(BUILD)/tools/fitcheck $(BUILD)/tools/makescans \
      $(BUILD)/tools/train $(BUILD)/tools/evalrecovery \
      $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	@mkdir -p reports $(BUILD)/scans
	$(BUILD)/tools/evalcollection --db models/clusters.db --collection $(COLLECTION) \
	    --out reports/collection.json
	$(BUILD)/tools/fitcheck --cases 20 --json reports/fitting.json
	test -f $(BUILD)/scans/dataset.bin || $(BUILD)/tools/makescans --db models/clusters.db \
	    --collection $(COLLECTION) --out $(BUILD)/scans/dataset.bin --seed $(SEED)
	$(BUILD)/tools/train --eval-only --data $(BUILD)/scans/dataset.bin --db models/clusters.db \
	    --out models/net.weights --report reports/classifier.json
	$(BUILD)/tools/evalrecovery --models models --collection $(COLLECTION) \
	    --out reports/recovery.json --per-family 20

# Debian's python3 (python3-torch lives there), whatever else comes first on PATH.
PYTHON ?= $(if $(wildcard /usr/bin/python3),/usr/bin/python3,python3)
# bench_net leaves its input and our probabilities for torch_compare.py, which checks
# PyTorch gives the same on the same weights (and says so when python3-torch is missing).
bench: $(BENCH_BIN) $(GEN_DIR)/collection.json
	@for b in $(BENCH_BIN); do echo "# $$b"; $$b || exit 1; done
	@echo "# bench/torch_compare.py"; $(PYTHON) bench/torch_compare.py

install: all
	install -d $(DESTDIR)$(PREFIX)/lib $(DESTDIR)$(PREFIX)/include/scanparse \
	    $(DESTDIR)$(PREFIX)/share/scanparse/templates
	install -m 644 $(LIB) $(DESTDIR)$(PREFIX)/lib/
	install -m 644 core/*.h $(DESTDIR)$(PREFIX)/include/scanparse/
	install -m 644 models/templates/*.json $(DESTDIR)$(PREFIX)/share/scanparse/templates/

uninstall:
	rm -f $(DESTDIR)$(PREFIX)/lib/libscanparse.a
	rm -rf $(DESTDIR)$(PREFIX)/include/scanparse $(DESTDIR)$(PREFIX)/share/scanparse

clean:
	rm -rf build

-include $(CORE_OBJ:.o=.d) $(TEST_OBJ:.o=.d) $(GEN_OBJ:.o=.d) $(TLIB_OBJ:.o=.d) $(PROTO_OBJ:.o=.d) \
         $(DAEMON_OBJ:.o=.d) $(CLIENT_OBJ:.o=.d) $(BROKER_OBJ:.o=.d) $(BENCH_SRC:bench/%.c=$(BUILD)/bench/%.d) \
         $(TOOL_SRC:tools/%.c=$(BUILD)/tools/%.d)

# --- service: protocol, daemon, client (issue 6) ----------------------------------------
# The test runner links the client library (proto/client.c, libzmq) to talk to the real
# daemon; test-asan builds the ASan daemon and client beside the ASan runner, so that the
# daemon tests run them (a runner finds its binaries in its own build folder).
$(TEST_BIN): LDLIBS += $(SERVICE_LIBS)
$(TEST_BIN): | $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN)

.PHONY: demo install-service uninstall-service

# make demo: the daemon on a loopback port with the shipped models, the shipped chair scan
# fitted through the client, the result files listed, the daemon stopped.
DEMO_DIR      ?= $(BUILD)/demo
DEMO_ENDPOINT ?= tcp://127.0.0.1:5599
demo: $(DAEMON_BIN) $(CLIENT_BIN) $(GEN_DIR)/collection.json
	@rm -rf $(DEMO_DIR) && mkdir -p $(DEMO_DIR)
	@$(DAEMON_BIN) --endpoint $(DEMO_ENDPOINT) --models models --collection $(GEN_DIR) \
	    2>$(DEMO_DIR)/daemon.log & echo $$! > $(DEMO_DIR)/daemon.pid
	@$(CLIENT_BIN) ping --endpoint $(DEMO_ENDPOINT) --timeout 1 --retries 20
	@$(CLIENT_BIN) parse tests/data/pcn-partial/chair.pcd --endpoint $(DEMO_ENDPOINT) \
	    --timeout 30 --out $(DEMO_DIR); rc=$$?; \
	    kill -TERM `cat $(DEMO_DIR)/daemon.pid`; \
	    while kill -0 `cat $(DEMO_DIR)/daemon.pid` 2>/dev/null; do sleep 0.1; done; \
	    ls -l $(DEMO_DIR); exit $$rc

# Installed by `make install` too: binaries, the unit and an example config (kept when one
# is there already). The unit expects PREFIX=/usr/local (edit ExecStart otherwise).
install: install-service
install-service: $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN)
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/lib/systemd/system \
	    $(DESTDIR)/etc/scanparse $(DESTDIR)$(PREFIX)/share/scanparse/templates \
	    $(DESTDIR)$(PREFIX)/share/doc/scanparse
	install -m 755 $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN) $(DESTDIR)$(PREFIX)/bin/
	install -m 644 systemd/scanparsed.service systemd/scanparse-broker.service \
	    $(DESTDIR)$(PREFIX)/lib/systemd/system/
	install -m 644 models/templates/*.json $(DESTDIR)$(PREFIX)/share/scanparse/templates/
	install -m 644 proto/PROTOCOL.md $(DESTDIR)$(PREFIX)/share/doc/scanparse/
	test -e $(DESTDIR)/etc/scanparse/scanparsed.conf || \
	    install -m 644 systemd/scanparsed.conf $(DESTDIR)/etc/scanparse/scanparsed.conf

uninstall: uninstall-service
uninstall-service:
	rm -f $(DESTDIR)$(PREFIX)/bin/scanparsed $(DESTDIR)$(PREFIX)/bin/scanparse \
	    $(DESTDIR)$(PREFIX)/bin/scanparse-broker \
	    $(DESTDIR)$(PREFIX)/lib/systemd/system/scanparsed.service \
	    $(DESTDIR)$(PREFIX)/lib/systemd/system/scanparse-broker.service
	rm -rf $(DESTDIR)$(PREFIX)/share/doc/scanparse

# --- fuzzing (issue 7): libFuzzer harnesses of the parsers that meet outside bytes --------
# fuzz/README.md says what each target covers. `make fuzz` builds build/fuzz/fuzz_<target>
# (clang, ASan+UBSan) and runs each target FUZZ_SECONDS, one after another, at nice 10;
# `make fuzz-ci` runs each FUZZ_CI_SECONDS. Each run writes build/fuzz/<target>.json (its
# executions, seconds, crashes, corpus) and fails the target on any crash, hang, leak or
# sanitizer report. FUZZ_TARGETS=pcd picks targets.
FUZZ_CC         ?= clang
FUZZ_BUILD      := $(BUILD)/fuzz
FUZZ_TARGETS    ?= proto pcd ply xyz obj off template clusterdb net config
FUZZ_SECONDS    ?= 300
FUZZ_CI_SECONDS ?= 15
FUZZ_SAN        := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_CFLAGS     := -std=c11 -O1 -g -Wall -Wextra -Werror -Wno-unknown-pragmas \
                   -D_POSIX_C_SOURCE=200809L -Icore -Iproto -Idaemon -Ifuzz $(PKG_CFLAGS) \
                   $(FUZZ_SAN) -fsanitize=fuzzer-no-link
# The parsers and what they need (no OpenMP: the fitting code is not linked).
FUZZ_LIB_SRC    := core/error.c core/fileio.c core/token.c core/mesh.c core/meshio.c \
                   core/pointio.c core/geometry.c core/rng.c core/template.c core/lebuf.c \
                   core/clusterdb.c core/net.c proto/proto.c proto/protojson.c \
                   proto/request.c proto/reply.c daemon/config.c daemon/log.c
FUZZ_LIB_OBJ    := $(FUZZ_LIB_SRC:%.c=$(FUZZ_BUILD)/obj/%.o)
FUZZ_LIB        := $(FUZZ_BUILD)/libparsers.a
FUZZ_BIN        := $(FUZZ_TARGETS:%=$(FUZZ_BUILD)/fuzz_%)

.PHONY: fuzz fuzz-ci fuzz-build

$(FUZZ_BUILD)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -MMD -MP -c $< -o $@

$(FUZZ_LIB): $(FUZZ_LIB_OBJ)
	rm -f $@
	ar rcs $@ $^

$(FUZZ_BUILD)/fuzz_%: $(FUZZ_BUILD)/obj/fuzz/fuzz_%.o $(FUZZ_LIB)
	$(FUZZ_CC) $(FUZZ_SAN) -fsanitize=fuzzer $^ $(PKG_LIBS) -lm -o $@

fuzz-build: $(FUZZ_BIN)

fuzz: fuzz-build
	@fail=0; for t in $(FUZZ_TARGETS); do \
	    fuzz/run.sh $$t $(FUZZ_SECONDS) $(FUZZ_BUILD) || fail=1; done; exit $$fail

fuzz-ci: fuzz-build
	@fail=0; for t in $(FUZZ_TARGETS); do \
	    fuzz/run.sh $$t $(FUZZ_CI_SECONDS) $(FUZZ_BUILD) || fail=1; done; exit $$fail

-include $(FUZZ_LIB_OBJ:.o=.d) $(FUZZ_TARGETS:%=$(FUZZ_BUILD)/obj/fuzz/fuzz_%.d)

# The generator of the binary seed files (run by hand, see fuzz/seeds.c): gcc, no fuzzer.
$(FUZZ_BUILD)/seeds: $(BUILD)/fuzz/seeds.o $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(PROTO_LIB) $(LIB) $(LDLIBS) -o $@
