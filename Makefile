# scanparse - one plain Makefile. Targets: all (default), test, test-asan, test-tsan,
# test-valgrind, test-install, test-demo, test-python, check-layers, bench, models, eval, reliability,
# fuzz, fuzz-ci, demo, install, uninstall, clean. Parallel-safe: every rule writes only
# its own target, and objects of different build flavours live in different folders under
# build/. docs/ARCHITECTURE.md draws the layers that the include flags below enforce.

BUILD      ?= build
PREFIX     ?= /usr/local
DESTDIR    ?=
CC         ?= gcc
OPT        ?= -O2
SAN_FLAGS  ?=
# Debian's python3 (python3-torch lives there), whatever else comes first on PATH.
PYTHON     ?= $(if $(wildcard /usr/bin/python3),/usr/bin/python3,python3)

# --- packages: asked of pkg-config (tools/debian-packages.txt installs them) -------------
# Debian 12's libev-dev ships no .pc file: -lev and the default include path then.
PKGS := libcjson openblas libzmq libsystemd zlib
ifneq ($(filter-out clean,$(or $(MAKECMDGOALS),all)),)
ifneq ($(shell pkg-config --exists $(PKGS) && echo ok),ok)
$(error pkg-config does not find all of $(PKGS): tools/debian-deps installs them)
endif
endif
CJSON_CFLAGS   := $(shell pkg-config --cflags libcjson)
CJSON_LIBS     := $(shell pkg-config --libs libcjson)
BLAS_CFLAGS    := $(shell pkg-config --cflags openblas)
BLAS_LIBS      := $(shell pkg-config --libs openblas)
ZMQ_CFLAGS     := $(shell pkg-config --cflags libzmq)
ZMQ_LIBS       := $(shell pkg-config --libs libzmq)
EV_CFLAGS      := $(shell pkg-config --cflags libev 2>/dev/null)
EV_LIBS        := $(or $(shell pkg-config --libs libev 2>/dev/null),-lev)
SYSTEMD_CFLAGS := $(shell pkg-config --cflags libsystemd)
SYSTEMD_LIBS   := $(shell pkg-config --libs libsystemd)
ZLIB_CFLAGS    := $(shell pkg-config --cflags zlib)
ZLIB_LIBS      := $(shell pkg-config --libs zlib)

WARN_FLAGS := -Wall -Wextra -Werror -Wshadow -Wmissing-prototypes -Wstrict-prototypes
CFLAGS   += -std=c11 $(OPT) -g $(WARN_FLAGS) -fopenmp -D_POSIX_C_SOURCE=200809L -fno-math-errno \
            $(SAN_FLAGS)
LDFLAGS  += -fopenmp $(SAN_FLAGS)
LDLIBS   += $(CJSON_LIBS) $(BLAS_LIBS) -lm
SERVICE_LIBS := $(ZMQ_LIBS) $(EV_LIBS) $(SYSTEMD_LIBS) -lpthread
RENDER_LIBS  := $(ZLIB_LIBS)

# --- layers: what each folder's objects may include ---------------------------------------
# The arrows of docs/ARCHITECTURE.md, enforced: an object is compiled with the include
# folders of its own layer and of the layers it may depend on, and no others, so an
# include across a forbidden arrow fails to compile (check-layers proves it). Headers of
# a layer are reached only through these flags (no "../" includes; check-layers greps).
#   core   -> libc, libm, OpenMP, cJSON (its data files), BLAS (the network), zlib (CRC-32)
#   proto  -> cJSON, libzmq (the client library)
#   render -> core, zlib
#   daemon -> proto, core, libev, libzmq, libsystemd
#   client -> proto, render, core
#   broker -> the daemon's log module, proto, libzmq, libsystemd
#   tools  -> tools/lib, render, proto (the codec: scanparse-local checks requests with the
#             daemon's decoder), core; tools/gen -> tools/lib, core
#   bench  -> proto, core;  tests -> everything they test
# core/ is one layer in sub-folders by the paper's sections (docs/ARCHITECTURE.md); its
# headers are reached by name through one -I per sub-folder.
CORE_I     := $(patsubst %/,-I%,$(sort $(dir $(wildcard core/*/*.h))))
CORE_INC   := $(CORE_I) $(CJSON_CFLAGS) $(BLAS_CFLAGS) $(ZLIB_CFLAGS)
PROTO_INC  := -Iproto $(CJSON_CFLAGS) $(ZMQ_CFLAGS)
RENDER_INC := -Irender $(CORE_I) $(CJSON_CFLAGS) $(ZLIB_CFLAGS)
DAEMON_INC := -Idaemon -Iproto $(CORE_I) $(CJSON_CFLAGS) $(ZMQ_CFLAGS) $(EV_CFLAGS) $(SYSTEMD_CFLAGS)
CLIENT_INC := -Iclient -Iproto -Irender $(CORE_I) $(CJSON_CFLAGS)
BROKER_INC := -Ibroker -Idaemon -Iproto $(ZMQ_CFLAGS) $(SYSTEMD_CFLAGS) $(CJSON_CFLAGS)
TLIB_INC   := -Itools/lib $(CORE_I) $(CJSON_CFLAGS)
TOOLS_INC  := -Itools/lib -Irender -Iproto $(CORE_I) $(CJSON_CFLAGS)
GEN_INC    := -Itools/gen -Itools/lib -Irender $(CORE_I) $(CJSON_CFLAGS)
BENCH_INC  := -Iproto $(CORE_I) $(CJSON_CFLAGS) $(BLAS_CFLAGS) $(ZMQ_CFLAGS)
TESTS_INC  := -Itests -Idaemon -Iproto -Irender -Itools/lib $(CORE_I) $(CJSON_CFLAGS) $(BLAS_CFLAGS) \
              $(ZMQ_CFLAGS)
FUZZ_INC   := -Ifuzz -Idaemon -Iproto $(CORE_I) $(CJSON_CFLAGS)

# The longer stem (tools/gen/, tests/reliability/) wins over the shorter (tools/, tests/).
$(BUILD)/core/%.o:      LAYER_INC = $(CORE_INC)
$(BUILD)/proto/%.o:     LAYER_INC = $(PROTO_INC)
$(BUILD)/render/%.o:    LAYER_INC = $(RENDER_INC)
$(BUILD)/daemon/%.o:    LAYER_INC = $(DAEMON_INC)
$(BUILD)/client/%.o:    LAYER_INC = $(CLIENT_INC)
$(BUILD)/broker/%.o:    LAYER_INC = $(BROKER_INC)
$(BUILD)/tools/%.o:     LAYER_INC = $(TOOLS_INC)
$(BUILD)/tools/lib/%.o: LAYER_INC = $(TLIB_INC)
$(BUILD)/tools/gen/%.o: LAYER_INC = $(GEN_INC)
$(BUILD)/bench/%.o:     LAYER_INC = $(BENCH_INC)
$(BUILD)/tests/%.o:     LAYER_INC = $(TESTS_INC)
$(BUILD)/fuzz/%.o:      LAYER_INC = $(FUZZ_INC)

# Arrows that must not exist (LAYER:header, a header of a layer it may not see) and some
# that must (so that a probe fails for its include and not for a broken command line).
LAYER_FORBIDDEN := CORE:proto.h CORE:client.h CORE:server.h CORE:job.h CORE:render.h \
                   CORE:progress.h CORE:scenecmd.h PROTO:geometry.h PROTO:pipeline.h \
                   PROTO:server.h PROTO:render.h RENDER:proto.h RENDER:server.h \
                   DAEMON:render.h DAEMON:scenecmd.h DAEMON:progress.h CLIENT:server.h \
                   CLIENT:job.h BROKER:pipeline.h TLIB:proto.h TLIB:render.h TOOLS:job.h \
                   TOOLS:server.h GEN:proto.h BENCH:server.h
LAYER_ALLOWED   := CORE:geometry.h CORE:pipeline.h PROTO:proto.h PROTO:client.h RENDER:render.h \
                   RENDER:mesh.h DAEMON:server.h DAEMON:proto.h DAEMON:pipeline.h \
                   CLIENT:scenecmd.h CLIENT:client.h CLIENT:render.h CLIENT:pipeline.h \
                   BROKER:log.h BROKER:proto.h TLIB:progress.h TOOLS:render.h TOOLS:proto.h \
                   GEN:progress.h GEN:mesh.h GEN:image.h GEN:tile.h BENCH:client.h \
                   BENCH:pipeline.h

# --- sources and objects ------------------------------------------------------------------
CORE_SRC   := $(sort $(wildcard core/*/*.c))
PROTO_SRC  := $(sort $(wildcard proto/*.c))
RENDER_SRC := $(sort $(wildcard render/*.c))
DAEMON_SRC := $(sort $(wildcard daemon/*.c))
CLIENT_SRC := $(sort $(wildcard client/*.c))
BROKER_SRC := $(sort $(wildcard broker/*.c))
TOOL_SRC   := $(sort $(wildcard tools/*.c))
TLIB_SRC   := $(sort $(wildcard tools/lib/*.c))
GEN_SRC    := $(sort $(wildcard tools/gen/*.c))
BENCH_SRC  := $(sort $(wildcard bench/*.c))
TEST_SRC   := $(sort $(wildcard tests/*.c))

CORE_OBJ   := $(CORE_SRC:%.c=$(BUILD)/%.o)
PROTO_OBJ  := $(PROTO_SRC:%.c=$(BUILD)/%.o)
RENDER_OBJ := $(RENDER_SRC:%.c=$(BUILD)/%.o)
DAEMON_OBJ := $(DAEMON_SRC:%.c=$(BUILD)/%.o)
CLIENT_OBJ := $(CLIENT_SRC:%.c=$(BUILD)/%.o)
BROKER_OBJ := $(BROKER_SRC:%.c=$(BUILD)/%.o)
TLIB_OBJ   := $(TLIB_SRC:%.c=$(BUILD)/%.o)
GEN_OBJ    := $(GEN_SRC:%.c=$(BUILD)/%.o)
TEST_OBJ   := $(TEST_SRC:%.c=$(BUILD)/%.o)
TOOL_BIN   := $(TOOL_SRC:tools/%.c=$(BUILD)/tools/%)
BENCH_BIN  := $(BENCH_SRC:bench/%.c=$(BUILD)/bench/%)

# Libraries and multi-file programs: each folder links into one, built when it has sources.
LIB        := $(BUILD)/libscanparse.a
PROTO_LIB  := $(if $(PROTO_SRC),$(BUILD)/libscanproto.a)
# libscanparse-client: proto/ as a shared library for programs of one's own (see below).
CLIENT_SO_NAME := libscanparse-client.so.0
CLIENT_SO  := $(if $(PROTO_SRC),$(BUILD)/$(CLIENT_SO_NAME))
# The rasteriser and PNG files (render/): the client's `render` and the contact sheets.
RENDER_LIB := $(if $(RENDER_SRC),$(BUILD)/libscanrender.a)
TLIB       := $(BUILD)/libsptools.a
# The daemon's modules but its main, for the unit tests of the cache and the pool.
DAEMON_LIB := $(if $(DAEMON_SRC),$(BUILD)/libscandaemon.a)
DAEMON_BIN := $(if $(DAEMON_SRC),$(BUILD)/daemon/scanparsed)
CLIENT_BIN := $(if $(CLIENT_SRC),$(BUILD)/client/scanparse)
BROKER_BIN := $(if $(BROKER_SRC),$(BUILD)/broker/scanparse-broker)
GEN_BIN    := $(if $(GEN_SRC),$(BUILD)/tools/scanparse-gen)
TEST_BIN   := $(BUILD)/tests/run_tests
REL_BIN    := $(BUILD)/tests/reliability/reliability
# The runner linked with tests/selftest/ (a passing, a failing, a crashing and a hanging
# test) instead of the real tests: tests/test_runner.c runs it and reads what it says.
SELFTEST_BIN := $(BUILD)/tests/selftest/run_selftest

.SECONDARY:

.PHONY: all test test-asan test-tsan test-valgrind test-install test-demo test-python check-layers \
        bench models eval collection reliability reliability-asan fuzz fuzz-ci fuzz-build \
        demo install install-service install-list uninstall uninstall-service gltf-validator \
        clean

all: $(LIB) $(PROTO_LIB) $(CLIENT_SO) $(RENDER_LIB) $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN) \
     $(TOOL_BIN) $(GEN_BIN) $(BENCH_BIN) $(TEST_BIN) $(SELFTEST_BIN) $(REL_BIN)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(LAYER_INC) -MMD -MP -c $< -o $@

# --- libraries: core (libscanparse), proto, render, the tools' shared code -----------------
$(LIB): $(CORE_OBJ)
$(BUILD)/libscanproto.a: $(PROTO_OBJ)
$(BUILD)/libscanrender.a: $(RENDER_OBJ)
# Code shared by the offline tools (progress lines, ...): printing lives here, not in core/.
$(TLIB): $(TLIB_OBJ)
$(BUILD)/libscandaemon.a: $(filter-out $(BUILD)/daemon/main.o,$(DAEMON_OBJ))
$(LIB) $(BUILD)/libscanproto.a $(BUILD)/libscanrender.a $(TLIB) $(BUILD)/libscandaemon.a:
	@mkdir -p $(dir $@)
	rm -f $@
	ar rcs $@ $^

# --- programs: daemon, client, broker, offline tools, collection generator -----------------
$(BUILD)/daemon/scanparsed: $(DAEMON_OBJ) $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(DAEMON_OBJ) $(PROTO_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

$(BUILD)/client/scanparse: $(CLIENT_OBJ) $(PROTO_LIB) $(RENDER_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(CLIENT_OBJ) $(PROTO_LIB) $(RENDER_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) \
	    $(RENDER_LIBS) -o $@

# The broker logs the way the daemon does, with the daemon's log module.
$(BUILD)/broker/scanparse-broker: $(BROKER_OBJ) $(BUILD)/daemon/log.o
	$(CC) $(LDFLAGS) $^ $(SERVICE_LIBS) -o $@

$(BUILD)/tools/%: $(BUILD)/tools/%.o $(TLIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(TLIB) $(LIB) $(LDLIBS) -o $@

# The local tool checks its options with the protocol's decoder (proto/, cJSON only), so
# it refuses what the daemon refuses, runs a request through the daemon's mapping of a
# request to core's inputs, and writes its results through the daemon's mapping of a
# result to a reply and the client's result folder writer (one result format).
LOCAL_SHARED := $(BUILD)/daemon/requestmap.o $(BUILD)/daemon/resultreply.o \
                $(BUILD)/client/resultdir.o $(BUILD)/client/numbers.o
$(BUILD)/tools/scanparse-local.o: LAYER_INC = $(TOOLS_INC) -Idaemon -Iclient
$(BUILD)/tools/scanparse-local: $(BUILD)/tools/scanparse-local.o $(LOCAL_SHARED) $(PROTO_LIB) \
                                $(TLIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(LOCAL_SHARED) $(PROTO_LIB) $(TLIB) $(LIB) $(LDLIBS) -o $@

# Installed programs find installed models: the install prefix is compiled into
# core/io/datadir.c (SCANPARSE_DATADIR overrides it at run time). A stamp holding the prefix
# (rewritten when PREFIX changes, read when the Makefile is) rebuilds it then; a rule-made
# stamp would not do, as .SECONDARY lets a missing prerequisite be.
PREFIX_STAMP := $(BUILD)/.prefix
$(shell mkdir -p $(BUILD) && [ "`cat $(PREFIX_STAMP) 2>/dev/null`" = "$(abspath $(PREFIX))" ] || \
    echo "$(abspath $(PREFIX))" > $(PREFIX_STAMP))
$(BUILD)/core/io/datadir.o: CFLAGS += -DSP_DATADIR='"$(abspath $(PREFIX))/share/scanparse"'
$(BUILD)/core/io/datadir.o: $(PREFIX_STAMP)

# libscanparse-client: the protocol's codec and the ZeroMQ client (proto/) as a shared
# library, with proto.h, client.h and keys.h and scanparse.pc, for programs of one's own
# (README, "From C"). Position-independent objects of their own, beside the static ones.
PIC_OBJ        := $(PROTO_SRC:%.c=$(BUILD)/pic/%.o)
$(BUILD)/pic/%.o: LAYER_INC = $(PROTO_INC)
$(BUILD)/pic/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(LAYER_INC) -fPIC -MMD -MP -c $< -o $@
$(CLIENT_SO): $(PIC_OBJ)
	$(CC) -shared -Wl,-soname,$(CLIENT_SO_NAME) $(SAN_FLAGS) $^ $(ZMQ_LIBS) $(CJSON_LIBS) -lm -o $@
-include $(PIC_OBJ:.o=.d)

# The contact sheets of make eval draw results with render/.
$(BUILD)/tools/contactsheet: $(BUILD)/tools/contactsheet.o $(RENDER_LIB) $(TLIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(RENDER_LIB) $(TLIB) $(LIB) $(LDLIBS) $(RENDER_LIBS) -o $@

$(BUILD)/tools/scanparse-gen: $(GEN_OBJ) $(TLIB) $(RENDER_LIB) $(LIB)
	$(CC) $(LDFLAGS) $(GEN_OBJ) $(TLIB) $(RENDER_LIB) $(LIB) $(LDLIBS) $(RENDER_LIBS) -o $@

# --- collection, models and evaluation -----------------------------------------------------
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
# MODELS=OUT writes the models there (the templates copied in) instead of models/; a
# collection of one's own (COLLECTION=DIR) must name one, so the shipped models are never
# overwritten by accident. DIR/labels.json maps the meshes' part names to the families'
# (core/io/labelmap.h); buildmodels checks them, and the output folder, before any fitting.
# Views per shape and passes over them. The net learns the views it is shown by heart (a
# 12-epoch run on 8 views per shape: 0.90 top-1 on those views, 0.46 on 2 new views of the
# same shapes, `train --eval-on training`); three times the views in a third of the epochs
# costs the same time and generalises better (models/README.md, "Training data").
SCANS ?= 24
EPOCHS ?= 4
MODELS ?= models
OWN_MODELS := $(filter-out models models/ ./models,$(MODELS))
SCANS_DIR  := $(BUILD)/scans$(if $(OWN_MODELS),-$(notdir $(abspath $(MODELS))))
MODELS_REPORT := $(if $(OWN_MODELS),$(MODELS)/classifier.json,reports/classifier.json)
models: $(BUILD)/tools/buildmodels $(BUILD)/tools/makescans $(BUILD)/tools/train \
        $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	@if [ "$(COLLECTION)" != "$(GEN_DIR)" ] && [ -z "$(OWN_MODELS)" ]; then \
	    echo "make models COLLECTION=$(COLLECTION) needs MODELS=OUT (a folder for the new" \
	         "models; models/ holds the shipped ones)" >&2; exit 2; fi
	@mkdir -p $(MODELS)/templates $(SCANS_DIR) reports
	$(if $(OWN_MODELS),cp models/templates/*.json $(MODELS)/templates/)
	$(BUILD)/tools/buildmodels --collection $(COLLECTION) --templates $(MODELS)/templates \
	    --out $(MODELS)/clusters.db --seed $(SEED)
	$(BUILD)/tools/makescans --db $(MODELS)/clusters.db --collection $(COLLECTION) \
	    --out $(SCANS_DIR)/dataset.bin --seed $(SEED) --scans $(SCANS)
	rm -f $(SCANS_DIR)/train.ckpt
	$(BUILD)/tools/train --data $(SCANS_DIR)/dataset.bin --db $(MODELS)/clusters.db \
	    --out $(MODELS)/net.weights --checkpoint $(SCANS_DIR)/train.ckpt --epochs $(EPOCHS) \
	    --seed $(SEED) --report $(MODELS_REPORT) --collection $(COLLECTION)
	@echo "models: $(MODELS) (scanparsed --models $(MODELS) --collection $(COLLECTION))"

UNKNOWN_DIR := $(BUILD)/unknown

# From the committed models, never rebuilding them (the classifier's scans and the
# held-out scans are regenerated from the seed, the former every time, so that they are
# never those of an older SCANS or database): about 20 minutes on 2 cores (evalposefree,
# 760 scans, about 4 of them and as many again at the sensor's full resolution; makescans
# 1.5).
eval: $(BUILD)/tools/evalcollection $(BUILD)/tools/fitcheck $(BUILD)/tools/makescans \
      $(BUILD)/tools/train $(BUILD)/tools/evalrecovery $(BUILD)/tools/evalscenes \
      $(BUILD)/tools/contactsheet $(BUILD)/tools/evalposefree $(UNKNOWN_DIR)/collection.json \
      $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	@mkdir -p reports $(BUILD)/scans $(BUILD)/eval
	$(BUILD)/tools/evalcollection --db models/clusters.db --collection $(COLLECTION) \
	    --out reports/collection.json
	$(BUILD)/tools/fitcheck --cases 20 --json reports/fitting.json
	$(BUILD)/tools/makescans --db models/clusters.db --collection $(COLLECTION) \
	    --out $(BUILD)/scans/dataset.bin --seed $(SEED) --scans $(SCANS)
	$(BUILD)/tools/train --eval-only --data $(BUILD)/scans/dataset.bin --db models/clusters.db \
	    --out models/net.weights --report reports/classifier.json
	rm -rf $(BUILD)/eval/results
	$(BUILD)/tools/evalrecovery --models models --collection $(COLLECTION) \
	    --out reports/recovery.json --per-family 20 --results $(BUILD)/eval/results
	$(BUILD)/tools/contactsheet --results $(BUILD)/eval/results --collection $(COLLECTION) \
	    --db models/clusters.db --out reports/contact
	$(BUILD)/tools/evalscenes --models models --collection $(COLLECTION) \
	    --out reports/scenes.json --per-family 6 --yaw-per-family 4
	$(BUILD)/tools/evalposefree --models models --collection $(COLLECTION) \
	    --unknown $(UNKNOWN_DIR) --out reports/posefree.json --per-family 10 --unknown-count 60
	$(BUILD)/tools/evalposefree --models models --collection $(COLLECTION) --resolution full \
	    --unknown $(UNKNOWN_DIR) --out reports/posefree_full_resolution.json --per-family 10 \
	    --unknown-count 60

# Objects of no family (tools/gen/unknown.c): never part of the collection or the models,
# generated on their own for the out-of-catalogue figures and the calibration (the folder
# is defined above eval, whose prerequisites name it).
$(UNKNOWN_DIR)/collection.json: $(BUILD)/tools/scanparse-gen
	$(BUILD)/tools/scanparse-gen --out $(UNKNOWN_DIR) --families unknown --per-family 120 \
	    --seed $(SEED) --format ply

# The answer's confidence map and the families' size ranges (models/calibration.json,
# models/sizes.json), refitted from the committed models and the seed (a few minutes);
# run it again after `make models`.
.PHONY: calibration
calibration: $(BUILD)/tools/calibrate $(UNKNOWN_DIR)/collection.json \
             $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	$(BUILD)/tools/calibrate --models models --collection $(COLLECTION) --sizes models/sizes.json
	$(BUILD)/tools/calibrate --models models --collection $(COLLECTION) --unknown $(UNKNOWN_DIR) \
	    --per-family 16 --conditions-per-shape 3 --unknown-count 60 --seed $(SEED) \
	    --out models/calibration.json

# Objects outside the catalogue, measured with models built without one family (issue 13):
# the collection without WITHOUT (the same meshes: each family is generated from its own
# seed), models built and calibrated on it, then evalposefree with WITHOUT's shapes as the
# objects of no family (reports/posefree_without_WITHOUT.json). About as long as make models.
WITHOUT      ?= lamp
ALL_FAMILIES := chair sofa bench table desk dresser monitor mug lamp airplane
WITHOUT_DIR  := $(BUILD)/without-$(WITHOUT)
comma := ,
empty :=
space := $(empty) $(empty)
.PHONY: eval-without
eval-without: $(BUILD)/tools/scanparse-gen $(BUILD)/tools/calibrate $(BUILD)/tools/evalposefree \
              $(UNKNOWN_DIR)/collection.json $(GEN_DIR)/collection.json
	$(BUILD)/tools/scanparse-gen --out $(WITHOUT_DIR)/collection --per-family $(PER_FAMILY) \
	    --seed $(SEED) --format ply \
	    --families $(subst $(space),$(comma),$(filter-out $(WITHOUT),$(ALL_FAMILIES)))
	$(MAKE) models COLLECTION=$(WITHOUT_DIR)/collection MODELS=$(WITHOUT_DIR)/models
	$(BUILD)/tools/calibrate --models $(WITHOUT_DIR)/models --collection $(WITHOUT_DIR)/collection \
	    --sizes $(WITHOUT_DIR)/models/sizes.json
	$(BUILD)/tools/calibrate --models $(WITHOUT_DIR)/models --collection $(WITHOUT_DIR)/collection \
	    --unknown $(UNKNOWN_DIR) --per-family 8 --conditions-per-shape 3 --unknown-count 60 \
	    --seed $(SEED) --out $(WITHOUT_DIR)/models/calibration.json
	$(BUILD)/tools/evalposefree --models $(WITHOUT_DIR)/models --collection $(GEN_DIR) \
	    --unknown-family $(WITHOUT) --out reports/posefree_without_$(WITHOUT).json \
	    --per-family 4 --unknown-count 20

# --- tests: the runner, the sanitizer runs, the layer check ---------------------------------
# The runner links the client library (proto/client.c, libzmq) to talk to the real daemon;
# its daemon, generator and models-path tests run the programs of its own build folder, so
# test-asan builds the ASan daemon and client beside the ASan runner.
$(TEST_BIN): $(TEST_OBJ) $(DAEMON_LIB) $(PROTO_LIB) $(RENDER_LIB) $(TLIB) $(LIB) | $(GEN_BIN) \
             $(TOOL_BIN) $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN) $(SELFTEST_BIN)
	$(CC) $(LDFLAGS) $(TEST_OBJ) $(DAEMON_LIB) $(PROTO_LIB) $(RENDER_LIB) $(TLIB) $(LIB) $(LDLIBS) \
	    $(SERVICE_LIBS) $(RENDER_LIBS) -o $@

$(SELFTEST_BIN): $(BUILD)/tests/selftest/selftest.o $(BUILD)/tests/main.o
	$(CC) $(LDFLAGS) $^ -o $@

# Tests run from the repository root so that models/ and tests/data/ resolve.
test: $(TEST_BIN) check-layers
	$(TEST_BIN)

# The same tests under AddressSanitizer and UBSan, in their own build folder. The
# statistical tests run fewer cases there (SP_TEST_QUICK), with the same assertions. Each
# test runs in its own process (tests/main.c), so a leak report names its test; the
# sanitizer runs multiply each test's time limit by SAN_TEST_TIMEOUT_SCALE.
SAN_TEST_TIMEOUT_SCALE ?= 5
test-asan:
	$(MAKE) BUILD=build/asan OPT=-O1 \
	    SAN_FLAGS="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all" \
	    build/asan/tests/run_tests
	SP_TEST_QUICK=1 SP_TEST_TIMEOUT_SCALE=$(SAN_TEST_TIMEOUT_SCALE) ASAN_OPTIONS=detect_leaks=1 \
	    UBSAN_OPTIONS=print_stacktrace=1 build/asan/tests/run_tests

# make test-tsan: the daemon's integration tests (the tests that start the real daemon,
# the broker and the key files) under ThreadSanitizer, with the TSan daemon, broker and
# client of build/tsan. tests/tsan.supp says what is suppressed and why (libgomp's and
# libzmq's own synchronisation is invisible to TSan). OpenMP runs one thread per worker
# there (libgomp's teams are invisible to TSan; the daemon's threads are what is checked).
# A report makes the daemon exit 66, which its test sees as a failed stop.
# daemon_parse is left out: it first generates the collection with the TSan build of
# scanparse-gen (minutes there); the daemon code it runs is the fit tests' code.
TSAN_TESTS ?= daemon_tcp daemon_ipc daemon_answers daemon_sighup daemon_sigterm daemon_drain \
              daemon_client daemon_reply daemon_refuses daemon_lazy daemon_deadline \
              daemon_default daemon_curve broker keys pool_
# TSan instruments ifunc resolvers too, and the energy kernel's target_clones resolvers run
# before TSan is up (a crash at load): that one file is built uninstrumented there (pure
# arithmetic on buffers its caller owns).
build/tsan/core/fitting/energy.o: override SAN_FLAGS = -fno-omit-frame-pointer
test-tsan:
	$(MAKE) BUILD=build/tsan OPT=-O1 SAN_FLAGS="-fsanitize=thread -fno-omit-frame-pointer" \
	    build/tsan/tests/run_tests build/tsan/daemon/scanparsed build/tsan/client/scanparse \
	    $(if $(BROKER_SRC),build/tsan/broker/scanparse-broker)
	SP_TEST_QUICK=1 SP_TEST_TIMEOUT_SCALE=$(SAN_TEST_TIMEOUT_SCALE) OMP_NUM_THREADS=1 \
	    SP_TEST_DAEMON_FLAGS="--omp-threads 1" \
	    TSAN_OPTIONS="suppressions=$(CURDIR)/tests/tsan.supp exitcode=66 \
	    halt_on_error=0 second_deadlock_stack=1" build/tsan/tests/run_tests $(TSAN_TESTS)

# make test-valgrind: the daemon (of the plain build) under Valgrind memcheck for a few
# hundred fit jobs; fails on any memcheck error or definite leak (tests/valgrind_daemon.sh).
VALGRIND_JOBS ?= 300
test-valgrind: $(DAEMON_BIN) $(CLIENT_BIN)
	tests/valgrind_daemon.sh $(BUILD) $(VALGRIND_JOBS)

# make check-layers: each forbidden arrow of LAYER_FORBIDDEN must fail to compile with its
# layer's flags (for that include, not another reason), each of LAYER_ALLOWED must compile,
# and no source reaches past the flags with a "../" include.
layer_of = $($(word 1,$(subst :, ,$(1)))_INC)
header_of = $(word 2,$(subst :, ,$(1)))
check-layers:
	@$(foreach p,$(LAYER_FORBIDDEN),tests/layer_probe.sh forbidden $(p) $(call header_of,$(p)) \
	    $(CC) $(CFLAGS) $(call layer_of,$(p)) || exit 1;)
	@$(foreach p,$(LAYER_ALLOWED),tests/layer_probe.sh allowed $(p) $(call header_of,$(p)) \
	    $(CC) $(CFLAGS) $(call layer_of,$(p)) || exit 1;)
	@! grep -rn '#include *"\.\./' core proto render daemon client broker tools bench tests fuzz \
	    || { echo "check-layers: a \"../\" include reaches past the layer flags"; exit 1; }
	@echo "check-layers: $(words $(LAYER_FORBIDDEN)) forbidden includes fail," \
	    "$(words $(LAYER_ALLOWED)) allowed ones compile"

# The Python client's tests (client/python: Debian's python3-zmq and python3-numpy) against
# a real daemon of this build; its parse round trip needs the default collection.
test-python: $(DAEMON_BIN) $(CLIENT_BIN) $(if $(filter $(GEN_DIR),$(COLLECTION)),$(GEN_DIR)/collection.json)
	cd client/python && SCANPARSE_BUILD=$(abspath $(BUILD)) SCANPARSE_COLLECTION=$(abspath $(COLLECTION)) \
	    PYTHONDONTWRITEBYTECODE=1 $(PYTHON) -m unittest discover -s tests -v

# Installs into a fresh folder, checks the listed files, runs the installed programs there
# (scanparsed --check loads the installed models), uninstalls and checks what is left.
test-install: all $(GEN_DIR)/collection.json
	tests/install.sh

# make test-demo: `make demo` builds every program the README's "Using it" block runs (a dry
# run into an empty build folder), and a real demo run leaves the files the README lists,
# each parsing (tests/demo.sh).
test-demo:
	BUILD=$(BUILD) tests/demo.sh

# Khronos' glTF validator (npm), for tests/test_gltf.c: optional, never needed by CI; it
# goes into build/npm, not into the system.
gltf-validator:
	@mkdir -p $(BUILD)/npm
	npm install --no-audit --no-fund --prefix $(BUILD)/npm gltf-validator

# --- benchmarks -----------------------------------------------------------------------------
$(BUILD)/bench/%: $(BUILD)/bench/%.o $(LIB)
	$(CC) $(LDFLAGS) $< $(LIB) $(LDLIBS) -o $@

# The load generator talks to a real daemon through the client library.
$(BUILD)/bench/bench_daemon: $(BUILD)/bench/bench_daemon.o $(PROTO_LIB) $(LIB) | $(DAEMON_BIN) $(BROKER_BIN)
	$(CC) $(LDFLAGS) $< $(PROTO_LIB) $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

# bench_net leaves its input and our probabilities for torch_compare.py, which checks
# PyTorch gives the same on the same weights (and says so when python3-torch is missing).
bench: $(BENCH_BIN) $(GEN_DIR)/collection.json
	@for b in $(BENCH_BIN); do echo "# $$b"; $$b || exit 1; done
	@echo "# bench/torch_compare.py"; $(PYTHON) bench/torch_compare.py

# --- reliability: campaigns against the real daemon, sanitizer runs ------------------------
# make reliability: load, soak and fault campaigns and the bad-input catalogue, against
# build/daemon/scanparsed on loopback; writes reports/reliability.json and prints the
# table (tests/reliability/reliability.c says what each campaign does). A few minutes.
$(REL_BIN): $(BUILD)/tests/reliability/reliability.o $(BUILD)/tests/harness.o $(PROTO_LIB) $(LIB) \
            | $(DAEMON_BIN) $(CLIENT_BIN)
	$(CC) $(LDFLAGS) $(BUILD)/tests/reliability/reliability.o $(BUILD)/tests/harness.o $(PROTO_LIB) \
	    $(LIB) $(LDLIBS) $(SERVICE_LIBS) -o $@

RELIABILITY_ARGS ?=
reliability: $(REL_BIN) $(DAEMON_BIN) $(CLIENT_BIN)
	@mkdir -p reports
	$(REL_BIN) --build $(BUILD) --out reports/reliability.json $(RELIABILITY_ARGS)

# The same campaigns (fewer jobs) against the ASan+UBSan daemon of build/asan: every daemon
# must exit 0, so no input, fault or load there made a memory error, UB or a leak. Its
# report goes to build/asan/reliability.json (RSS is not judged under ASan). ~2 minutes.
reliability-asan:
	$(MAKE) BUILD=build/asan OPT=-O1 \
	    SAN_FLAGS="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all" \
	    build/asan/daemon/scanparsed build/asan/client/scanparse build/asan/tests/reliability/reliability
	ASAN_OPTIONS=detect_leaks=1 build/asan/tests/reliability/reliability --build build/asan \
	    --sanitizer --quick --soak-jobs 2000 --out build/asan/reliability.json

# --- fuzzing: libFuzzer harnesses of the parsers that meet outside bytes -------------------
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
# One include set for the parsers of several layers (the layers are enforced by the gcc
# build; these objects are the same sources).
FUZZ_CFLAGS     := -std=c11 -O1 -g $(WARN_FLAGS) -Wno-unknown-pragmas \
                   -D_POSIX_C_SOURCE=200809L $(FUZZ_INC) $(BLAS_CFLAGS) \
                   $(FUZZ_SAN) -fsanitize=fuzzer-no-link
# The parsers and what they need (no OpenMP: the fitting code is not linked).
FUZZ_LIB_SRC    := core/base/error.c core/io/fileio.c core/io/token.c core/io/textscan.c core/base/mesh.c \
                   core/io/meshio.c core/io/ply.c core/io/pointio.c core/base/geometry.c core/base/orderstats.c core/base/rng.c \
                   core/fitting/template.c core/io/lebuf.c core/collection/clusterdb.c core/classifier/net.c core/classifier/netlayers.c \
                   core/classifier/nettrain.c core/classifier/netfile.c proto/proto.c proto/protojson.c \
                   proto/request.c proto/reply.c proto/replydecode.c proto/scenereply.c \
                   daemon/config.c core/io/datadir.c daemon/log.c
FUZZ_LIB_OBJ    := $(FUZZ_LIB_SRC:%.c=$(FUZZ_BUILD)/obj/%.o)
FUZZ_LIB        := $(FUZZ_BUILD)/libparsers.a
FUZZ_BIN        := $(FUZZ_TARGETS:%=$(FUZZ_BUILD)/fuzz_%)

$(FUZZ_BUILD)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -MMD -MP -c $< -o $@

$(FUZZ_LIB): $(FUZZ_LIB_OBJ)
	rm -f $@
	ar rcs $@ $^

$(FUZZ_BUILD)/fuzz_%: $(FUZZ_BUILD)/obj/fuzz/fuzz_%.o $(FUZZ_LIB)
	$(FUZZ_CC) $(FUZZ_SAN) -fsanitize=fuzzer $^ $(CJSON_LIBS) $(BLAS_LIBS) $(ZLIB_LIBS) -lm -o $@

fuzz-build: $(FUZZ_BIN)

fuzz: fuzz-build
	@fail=0; for t in $(FUZZ_TARGETS); do \
	    fuzz/run.sh $$t $(FUZZ_SECONDS) $(FUZZ_BUILD) || fail=1; done; exit $$fail

fuzz-ci: fuzz-build
	@fail=0; for t in $(FUZZ_TARGETS); do \
	    fuzz/run.sh $$t $(FUZZ_CI_SECONDS) $(FUZZ_BUILD) || fail=1; done; exit $$fail

# The generator of the binary seed files (run by hand, see fuzz/seeds.c): gcc, no fuzzer.
$(FUZZ_BUILD)/seeds: $(BUILD)/fuzz/seeds.o $(PROTO_LIB) $(LIB)
	$(CC) $(LDFLAGS) $< $(PROTO_LIB) $(LIB) $(LDLIBS) -o $@

# --- install and uninstall ------------------------------------------------------------------
# make install PREFIX=/usr DESTDIR=... lays out what a Debian package holds (the lists are
# in INSTALL_* below and in `make install-list`): programs in bin/ (scanparsed too: users
# and tests run it as well as systemd), the model builders in lib/scanparse/ (build steps,
# not everyday commands), the models and the collection under share/scanparse/, manual
# pages under share/man/, the library and headers, the Python client under
# lib/python3/dist-packages, the unit under lib/systemd/system and the config under
# $(SYSCONFDIR)/scanparse (kept by uninstall when it is there: it is the admin's).
SYSCONFDIR  ?= /etc
# Where Debian's python3 looks: /usr/lib/python3/dist-packages for PREFIX=/usr, else
# PREFIX/lib/python3.X/dist-packages (/usr/local/lib/python3.11/dist-packages on Debian 12).
PYTHON_SITE ?= $(if $(filter /usr,$(PREFIX)),/usr/lib/python3/dist-packages,$(PREFIX)/lib/python$(shell \
    $(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])')/dist-packages)
INSTALL_BIN  := scanparsed scanparse scanparse-broker scanparse-local scanparse-gen scanparse-models
INSTALL_LIBEXEC := buildmodels makescans train
INSTALL_MAN1 := scanparse.1 scanparse-local.1 scanparse-gen.1 scanparse-models.1
INSTALL_MAN8 := scanparsed.8 scanparse-broker.8

install: all $(GEN_DIR)/collection.json install-service
	install -d $(DESTDIR)$(PREFIX)/lib $(DESTDIR)$(PREFIX)/include/scanparse \
	    $(DESTDIR)$(PREFIX)/share/scanparse/models/templates $(DESTDIR)$(PREFIX)/lib/scanparse \
	    $(DESTDIR)$(PREFIX)/share/man/man1 $(DESTDIR)$(PREFIX)/share/man/man8 \
	    $(DESTDIR)$(PYTHON_SITE)/scanparse_client
	install -m 644 $(LIB) $(DESTDIR)$(PREFIX)/lib/
	install -m 644 core/*/*.h $(DESTDIR)$(PREFIX)/include/scanparse/
	install -m 644 proto/proto.h proto/client.h proto/keys.h $(DESTDIR)$(PREFIX)/include/scanparse/
	install -d $(DESTDIR)$(PREFIX)/lib/pkgconfig
	install -m 755 $(CLIENT_SO) $(DESTDIR)$(PREFIX)/lib/
	ln -sf $(CLIENT_SO_NAME) $(DESTDIR)$(PREFIX)/lib/libscanparse-client.so
	sed -e 's|@PREFIX@|$(PREFIX)|g' -e 's|@VERSION@|0.1.0|g' client/scanparse.pc.in \
	    > $(DESTDIR)$(PREFIX)/lib/pkgconfig/scanparse.pc
	chmod 644 $(DESTDIR)$(PREFIX)/lib/pkgconfig/scanparse.pc
	install -m 644 models/templates/*.json $(DESTDIR)$(PREFIX)/share/scanparse/models/templates/
	install -m 644 models/clusters.db models/net.weights models/sizes.json \
	    models/calibration.json models/label_sources.json models/README.md \
	    $(DESTDIR)$(PREFIX)/share/scanparse/models/
	install -m 755 $(BUILD)/tools/scanparse-local $(BUILD)/tools/scanparse-gen \
	    $(BUILD)/tools/scanparse-models $(DESTDIR)$(PREFIX)/bin/
	install -m 755 $(addprefix $(BUILD)/tools/,$(INSTALL_LIBEXEC)) $(DESTDIR)$(PREFIX)/lib/scanparse/
	install -m 644 $(addprefix man/,$(INSTALL_MAN1)) $(DESTDIR)$(PREFIX)/share/man/man1/
	install -m 644 $(addprefix man/,$(INSTALL_MAN8)) $(DESTDIR)$(PREFIX)/share/man/man8/
	install -m 644 client/python/scanparse_client/*.py $(DESTDIR)$(PYTHON_SITE)/scanparse_client/
	rm -rf $(DESTDIR)$(PREFIX)/share/scanparse/collection
	cp -R $(GEN_DIR) $(DESTDIR)$(PREFIX)/share/scanparse/collection
	chmod -R u=rwX,go=rX $(DESTDIR)$(PREFIX)/share/scanparse/collection

# The service part of install (also on its own): binaries, the units and an example config
# (kept when one is there already). The units and the config get PREFIX and SYSCONFDIR.
install-service: $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN)
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/lib/systemd/system \
	    $(DESTDIR)$(SYSCONFDIR)/scanparse $(DESTDIR)$(PREFIX)/share/doc/scanparse
	install -m 755 $(DAEMON_BIN) $(CLIENT_BIN) $(BROKER_BIN) $(DESTDIR)$(PREFIX)/bin/
	for u in scanparsed scanparse-broker; do \
	    sed -e 's|/usr/local|$(PREFIX)|g' -e 's|/etc/scanparse|$(SYSCONFDIR)/scanparse|g' \
	        systemd/$$u.service > $(DESTDIR)$(PREFIX)/lib/systemd/system/$$u.service && \
	    chmod 644 $(DESTDIR)$(PREFIX)/lib/systemd/system/$$u.service || exit 1; \
	done
	install -m 644 proto/PROTOCOL.md $(DESTDIR)$(PREFIX)/share/doc/scanparse/
	test -e $(DESTDIR)$(SYSCONFDIR)/scanparse/scanparsed.conf || { \
	    sed -e 's|/usr/local|$(PREFIX)|g' systemd/scanparsed.conf \
	        > $(DESTDIR)$(SYSCONFDIR)/scanparse/scanparsed.conf && \
	    chmod 644 $(DESTDIR)$(SYSCONFDIR)/scanparse/scanparsed.conf; }

uninstall: uninstall-service
	rm -f $(DESTDIR)$(PREFIX)/lib/libscanparse.a $(DESTDIR)$(PREFIX)/lib/$(CLIENT_SO_NAME) \
	    $(DESTDIR)$(PREFIX)/lib/libscanparse-client.so $(DESTDIR)$(PREFIX)/lib/pkgconfig/scanparse.pc \
	    $(addprefix $(DESTDIR)$(PREFIX)/bin/,scanparse-local scanparse-gen scanparse-models) \
	    $(addprefix $(DESTDIR)$(PREFIX)/share/man/man1/,$(INSTALL_MAN1)) \
	    $(addprefix $(DESTDIR)$(PREFIX)/share/man/man8/,$(INSTALL_MAN8))
	rm -rf $(DESTDIR)$(PREFIX)/include/scanparse $(DESTDIR)$(PREFIX)/share/scanparse \
	    $(DESTDIR)$(PREFIX)/lib/scanparse $(DESTDIR)$(PYTHON_SITE)/scanparse_client

uninstall-service:
	rm -f $(DESTDIR)$(PREFIX)/bin/scanparsed $(DESTDIR)$(PREFIX)/bin/scanparse \
	    $(DESTDIR)$(PREFIX)/bin/scanparse-broker \
	    $(DESTDIR)$(PREFIX)/lib/systemd/system/scanparsed.service \
	    $(DESTDIR)$(PREFIX)/lib/systemd/system/scanparse-broker.service
	rm -rf $(DESTDIR)$(PREFIX)/share/doc/scanparse

# What `make install` puts where (relative to DESTDIR), one path a line: tests/install.sh
# checks the tree against it.
install-list:
	@for f in $(INSTALL_BIN); do echo $(PREFIX)/bin/$$f; done
	@for f in $(INSTALL_LIBEXEC); do echo $(PREFIX)/lib/scanparse/$$f; done
	@for f in $(INSTALL_MAN1); do echo $(PREFIX)/share/man/man1/$$f; done
	@for f in $(INSTALL_MAN8); do echo $(PREFIX)/share/man/man8/$$f; done
	@echo $(PREFIX)/lib/libscanparse.a
	@echo $(PREFIX)/lib/$(CLIENT_SO_NAME)
	@echo $(PREFIX)/lib/pkgconfig/scanparse.pc
	@echo $(PREFIX)/include/scanparse/client.h
	@echo $(PREFIX)/include/scanparse/pipeline.h
	@echo $(PREFIX)/share/scanparse/models/clusters.db
	@echo $(PREFIX)/share/scanparse/models/net.weights
	@echo $(PREFIX)/share/scanparse/models/sizes.json
	@echo $(PREFIX)/share/scanparse/models/calibration.json
	@echo $(PREFIX)/share/scanparse/models/label_sources.json
	@echo $(PREFIX)/share/scanparse/models/templates/families.json
	@echo $(PREFIX)/share/scanparse/collection/collection.json
	@echo $(PREFIX)/share/doc/scanparse/PROTOCOL.md
	@echo $(PYTHON_SITE)/scanparse_client/__init__.py
	@echo $(PREFIX)/lib/systemd/system/scanparsed.service
	@echo $(SYSCONFDIR)/scanparse/scanparsed.conf

# --- demo -----------------------------------------------------------------------------------
# make demo: the daemon on a loopback port with the shipped models, the shipped chair scan
# fitted through the client, the result files listed, the daemon stopped.
DEMO_DIR      ?= $(BUILD)/demo
DEMO_ENDPOINT ?= tcp://127.0.0.1:5599
# PCN's chair faces +X and is not in metres: its box (as a detector would give it, turned
# 90 degrees about +Y) and --unscaled say so.
DEMO_POSE := --pose-box -0.0003,-0.0022,-0.0002,0.456,0.739,0.478,1.5708 --unscaled
demo: $(DAEMON_BIN) $(CLIENT_BIN) $(BUILD)/tools/scanparse-local $(BUILD)/tools/scanparse-models \
      $(GEN_DIR)/collection.json
	@rm -rf $(DEMO_DIR) && mkdir -p $(DEMO_DIR)
	@$(DAEMON_BIN) --endpoint $(DEMO_ENDPOINT) --models models --collection $(GEN_DIR) \
	    2>$(DEMO_DIR)/daemon.log & echo $$! > $(DEMO_DIR)/daemon.pid
	@$(CLIENT_BIN) ping --endpoint $(DEMO_ENDPOINT) --timeout 1 --retries 20
	@$(CLIENT_BIN) parse tests/data/pcn-partial/chair.pcd --endpoint $(DEMO_ENDPOINT) \
	    --timeout 30 --out $(DEMO_DIR) $(DEMO_POSE) && \
	    $(CLIENT_BIN) render $(DEMO_DIR) --out $(DEMO_DIR)/chair.view.png; rc=$$?; \
	    kill -TERM `cat $(DEMO_DIR)/daemon.pid`; \
	    while kill -0 `cat $(DEMO_DIR)/daemon.pid` 2>/dev/null; do sleep 0.1; done; \
	    ls -l $(DEMO_DIR); exit $$rc

clean:
	rm -rf build

-include $(CORE_OBJ:.o=.d) $(PROTO_OBJ:.o=.d) $(RENDER_OBJ:.o=.d) $(DAEMON_OBJ:.o=.d) \
         $(CLIENT_OBJ:.o=.d) $(BROKER_OBJ:.o=.d) $(TLIB_OBJ:.o=.d) $(GEN_OBJ:.o=.d) \
         $(TEST_OBJ:.o=.d) $(BUILD)/tests/reliability/reliability.d $(BUILD)/tests/selftest/selftest.d \
         $(BENCH_SRC:bench/%.c=$(BUILD)/bench/%.d) $(TOOL_SRC:tools/%.c=$(BUILD)/tools/%.d) \
         $(FUZZ_LIB_OBJ:.o=.d) $(FUZZ_TARGETS:%=$(FUZZ_BUILD)/obj/fuzz/fuzz_%.d)

# --- the energy kernel's flags, check-vector, the aarch64 cross build --------------------
# The energy kernel is the hot loop: -O3 lets gcc vectorise it (-O2's cost model does
# not); -fno-trapping-math lets it compute both sides of a select (no value changes, see
# core/fitting/energy.c); -ffp-contract=off keeps every variant rounding as the scalar code does.
$(BUILD)/core/fitting/energy.o: OPT = -O3
$(BUILD)/core/fitting/energy.o: CFLAGS += -fno-trapping-math -ffp-contract=off
# CMA-ES's eigensolver rotates contiguous rows: -O3 makes them vector code (no value
# changes: no reassociation, and -std=c11 contracts no multiply-adds).
$(BUILD)/core/fitting/cmaes.o: OPT = -O3
# Core's CRC-32 is zlib's (core/collection/clusterdb.c): everything that links core links zlib.
LDLIBS += $(ZLIB_LIBS)
# bench_core times LAPACK's symmetric eigensolver (LAPACKE, liblapacke-dev) beside CMA-ES's.
$(BUILD)/bench/bench_core: LDLIBS += -llapacke

# make check-vector: tools/check-vector reads the kernel variants' object code and fails
# unless each does its loops in packed instructions of its width with no branch on data
# (a scalar epilogue or a compare and branch per point is what gcc falls back to).
# OBJDUMP names the disassembler of the build's target (aarch64-linux-gnu-objdump there).
OBJDUMP ?= objdump
CHECK_VECTOR_x86_64  := projection_baseline:xmm projection_avx2:ymm projection_avx512:zmm
CHECK_VECTOR_aarch64 := projection_neon:neon
CC_ARCH = $(firstword $(subst -, ,$(shell $(CC) -dumpmachine)))
.PHONY: check-vector
check-vector: $(BUILD)/core/fitting/energy.o
	tools/check-vector --objdump $(OBJDUMP) $< $(or $(CHECK_VECTOR_$(CC_ARCH)),none:none)

# make test-aarch64: core and its tests cross-compiled for aarch64 with Debian's
# gcc-aarch64-linux-gnu and the arm64 builds of the libraries (Debian multiarch:
# tools/debian-deps-arm64 installs them), check-vector on the NEON variant, then the core
# tests run under qemu-user. The tests are those of the modules the robots' ARM boards
# run hot (the kernel, the optimiser, the fit and what they stand on), SP_TEST_QUICK
# because qemu runs them some ten times slower than the host; the daemon's tests are left
# to the x86 run (they test sockets and threads, not arithmetic). One OpenMP thread there.
AARCH64_BUILD ?= build/aarch64
AARCH64_CC    ?= aarch64-linux-gnu-gcc
# pkg-config reads the arm64 .pc files; only core's packages are asked for (the cross build
# makes core and its tests, not the daemon).
AARCH64_FLAGS := BUILD=$(AARCH64_BUILD) CC=$(AARCH64_CC) OBJDUMP=aarch64-linux-gnu-objdump \
                 PKGS="libcjson openblas zlib"
AARCH64_PKG   := PKG_CONFIG_LIBDIR=/usr/lib/aarch64-linux-gnu/pkgconfig:/usr/share/pkgconfig
CORE_TEST_SRC := tests/main.c tests/test_energy.c tests/test_cmaes.c tests/test_fit.c \
                 tests/test_geometry.c tests/test_template.c tests/test_clusterdb.c \
                 tests/test_field.c tests/test_label.c tests/test_deform.c tests/test_sample.c \
                 tests/test_retrieve.c
CORE_TEST_BIN := $(BUILD)/tests/run_core_tests
$(CORE_TEST_BIN): $(CORE_TEST_SRC:%.c=$(BUILD)/%.o) $(LIB)
	$(CC) $(LDFLAGS) $^ $(LDLIBS) -o $@
# By name: all of those files' tests but the catalogue-wide fit (minutes natively), the
# field's timing (qemu's timing means nothing) and the tests that compare 1 and 2 OpenMP
# threads (threading, not arithmetic: the x86 run has them; under qemu-user every barrier
# of theirs took about a second). In one process (SP_TEST_NOFORK): qemu-user does not
# deliver the SIGCHLD the forking runner waits for with sigtimedwait, so every test would
# run into its time limit.
AARCH64_TESTS ?= energy cmaes_sphere cmaes_ellipsoid cmaes_rosenbrock cmaes_ipop cmaes_optimum \
                 cmaes_bad cmaes_ask cmaes_nan cmaes_cancel cmaes_budget cmaes_local cmaes_symeig \
                 rng_ fit_rejects fit_recovers fit_stops select_rejects box_ bounds_ union_ iou_ \
                 surface_ template_ instantiate_ mirror_ loader_ catalogue_loads catalogue_errors \
                 normalised_ cluster_database field_grid field_distance field_values field_carves \
                 field_one_ray field_with field_refuses points_take part_iou deform_ sample_ retrieve_ \
                 stats_
.PHONY: test-aarch64
test-aarch64:
	$(AARCH64_PKG) $(MAKE) $(AARCH64_FLAGS) $(AARCH64_BUILD)/tests/run_core_tests
	$(AARCH64_PKG) $(MAKE) $(AARCH64_FLAGS) check-vector
	SP_TEST_QUICK=1 SP_TEST_NOFORK=1 OMP_NUM_THREADS=1 QEMU_LD_PREFIX=/usr/aarch64-linux-gnu qemu-aarch64 \
	    $(AARCH64_BUILD)/tests/run_core_tests $(AARCH64_TESTS)
