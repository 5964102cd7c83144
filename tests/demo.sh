#!/bin/sh
# tests/demo.sh - `make demo`, the README's first command, builds what the README uses next
# and leaves what the README says it leaves.
# 1. The programs the README's "Using it" block runs (build/...): a dry run of `make demo`
#    into an empty build folder (`make -n`, nothing built) must link every one of them, so
#    a new user who ran only `make demo` can run the next block.
# 2. `make demo` itself, into a temporary DEMO_DIR on a free loopback port: the files the
#    README lists are there and parse (template.json as JSON naming a chair and the scan's
#    points, the PLY and PCD headers and their point counts, the OBJ's faces within its
#    vertices, the glTF binary's header, length and JSON chunk, the PNG's header), and
#    the daemon it started is gone.
# Run by `make test-demo` (and .ci/run). Prints "demo: ok" or the first failure.
set -eu
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
tmp=$(mktemp -d "${TMPDIR:-/tmp}/sp-demo-XXXXXX")
trap 'rm -rf "$tmp"' EXIT
fail() { echo "demo: FAIL: $*" >&2; exit 1; }

# 1. what make demo would build, from nothing
progs=$(awk '/^## Using it/ { on = 1; next } on && /^## / { exit } on' README.md |
        sed -n 's|^    \(build/[^ ]*\).*|\1|p' | sort -u)
[ -n "$progs" ] || fail "no build/ program in the README's \"Using it\" block"
make -n BUILD="$tmp/fresh" demo >"$tmp/plan" 2>&1 || { cat "$tmp/plan" >&2; fail "make -n demo"; }
n=0
for p in $progs; do
    grep -q -- "-o $tmp/fresh/${p#build/}\( \|\$\)" "$tmp/plan" ||
        fail "make demo does not build $p, which the README's \"Using it\" runs next"
    n=$((n + 1))
done

# 2. the demo itself
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
out="$tmp/demo"
make -s BUILD="$BUILD" demo DEMO_DIR="$out" DEMO_ENDPOINT="tcp://127.0.0.1:$port" \
    >"$tmp/log" 2>&1 || { cat "$tmp/log" >&2; fail "make demo"; }
pid=$(cat "$out/daemon.pid")
! kill -0 "$pid" 2>/dev/null || { kill "$pid"; fail "the demo's daemon ($pid) still runs"; }
python3 - "$out" <<'EOF' || fail "the demo's files (above)"
import json, os, struct, sys
d = sys.argv[1]
def path(name):
    p = os.path.join(d, name)
    if not os.path.isfile(p) or os.path.getsize(p) == 0:
        sys.exit("%s: missing or empty" % p)
    return p
def ply_vertices(name):
    data = open(path(name), "rb").read()
    end = data.find(b"end_header\n")
    head = data[:end].decode("ascii").split("\n") if end > 0 else []
    if not head or head[0] != "ply":
        sys.exit("%s: not a PLY file" % name)
    counts = [int(l.split()[2]) for l in head if l.startswith("element vertex ")]
    if not counts or counts[0] <= 0:
        sys.exit("%s: no vertices" % name)
    return counts[0]
t = json.load(open(path("template.json")))
if t.get("status") != "ok" or t["template"]["family"] != "chair" or t["points"] <= 0:
    sys.exit("template.json: status %r, family %r, points %r" %
             (t.get("status"), t.get("template", {}).get("family"), t.get("points")))
if ply_vertices("points.ply") != t["points"]:
    sys.exit("points.ply holds %d points, template.json says %d" %
             (ply_vertices("points.ply"), t["points"]))
pcd = open(path("points.pcd"), "rb").read(4096).decode("ascii", "replace").split("\n")
if ["POINTS %d" % t["points"]] != [l for l in pcd if l.startswith("POINTS ")]:
    sys.exit("points.pcd: not %d points" % t["points"])
ply_vertices("mesh.ply")
ply_vertices("boxes.ply")
for name in ("mesh.obj", "boxes.obj"):
    v = f = 0
    for line in open(path(name)):
        w = line.split()
        if w and w[0] == "v":
            v += 1
        elif w and w[0] == "f":
            f += 1
            if any(not 1 <= int(x.split("/")[0]) <= v for x in w[1:]):
                sys.exit("%s: face %d names a vertex beyond %d" % (name, f, v))
    if v == 0 or f == 0:
        sys.exit("%s: %d vertices, %d faces" % (name, v, f))
glb = open(path("mesh.glb"), "rb").read()
magic, version, length = struct.unpack_from("<4sII", glb)
clen, ctype = struct.unpack_from("<I4s", glb, 12)
if magic != b"glTF" or version != 2 or length != len(glb) or ctype != b"JSON":
    sys.exit("mesh.glb: not a glTF 2 binary of its own length")
if not json.loads(glb[20:20 + clen]).get("meshes"):
    sys.exit("mesh.glb: no meshes")
png = open(path("chair.view.png"), "rb").read(32)
w, h = struct.unpack(">II", png[16:24])
if png[:8] != b"\x89PNG\r\n\x1a\n" or png[12:16] != b"IHDR" or w == 0 or h == 0:
    sys.exit("chair.view.png: not a PNG picture")
EOF
echo "demo: ok (builds the $n programs of \"Using it\"; $(ls "$out" | wc -l) files in the demo folder parse)"
