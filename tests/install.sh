#!/bin/sh
# tests/install.sh - `make install` into a fresh DESTDIR, as a Debian package would lay it
# out (PREFIX=/usr), checked: every file `make install-list` names is there, the installed
# programs run from there (scanparsed --help and --check on the installed models and
# collection, scanparse --help, scanparse-local --help, the Python client imports), the
# unit and the config point into PREFIX; then `make uninstall` leaves only the config.
# Then a second install under a real prefix (PREFIX=that folder, no DESTDIR), where the
# compiled-in default paths are real: from a folder without models, the installed daemon
# and scanparse-local find the installed models and collection by themselves, the C example
# of the README ("From C") is built against the installed tree only (pkg-config
# scanparse.pc, libscanparse-client) and runs against that daemon.
# Run by `make test-install` (and .ci/run). Prints "install: ok" or the first failure.
set -eu
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
dest=$(mktemp -d "${TMPDIR:-/tmp}/sp-install-XXXXXX")
real=$(mktemp -d "${TMPDIR:-/tmp}/sp-prefix-XXXXXX")
pid=
cleanup() {
    [ -n "$pid" ] && kill "$pid" 2>/dev/null && wait "$pid" 2>/dev/null
    rm -rf "$dest" "$real"
    # the build folder goes back to the default prefix compiled in
    make -s BUILD="$BUILD" all >/dev/null 2>&1 || true
}
trap cleanup EXIT
fail() { echo "install: FAIL: $*" >&2; exit 1; }

make -s BUILD="$BUILD" install PREFIX=/usr DESTDIR="$dest" >"$dest.log" 2>&1 ||
    { cat "$dest.log" >&2; rm -f "$dest.log"; fail "make install"; }
rm -f "$dest.log"
n=0
for f in $(make -s BUILD="$BUILD" install-list PREFIX=/usr); do
    [ -f "$dest$f" ] || fail "$f not installed"
    n=$((n + 1))
done
# every file the pipeline reads from a model folder, so the installed daemon answers as the
# checkout's does (calibrated confidence, the families' sizes, the label sources)
for f in clusters.db net.weights sizes.json calibration.json label_sources.json; do
    cmp -s "models/$f" "$dest/usr/share/scanparse/models/$f" ||
        fail "/usr/share/scanparse/models/$f is not models/$f"
done
for f in scanparsed scanparse scanparse-local scanparse-gen; do
    [ -x "$dest/usr/bin/$f" ] || fail "/usr/bin/$f not executable"
done
"$dest/usr/bin/scanparsed" --help | grep -q "usage: scanparsed" || fail "scanparsed --help"
"$dest/usr/bin/scanparse" --help | grep -q "usage: scanparse" || fail "scanparse --help"
"$dest/usr/bin/scanparse-local" --help | grep -q "usage: scanparse-local" ||
    fail "scanparse-local --help"
"$dest/usr/bin/scanparsed" --models "$dest/usr/share/scanparse/models" \
    --collection "$dest/usr/share/scanparse/collection" --check >"$dest/check.txt" 2>&1 ||
    { cat "$dest/check.txt" >&2; fail "scanparsed --check on the installed models"; }
grep -q "ExecStart=/usr/bin/scanparsed --config /etc/scanparse/scanparsed.conf" \
    "$dest/usr/lib/systemd/system/scanparsed.service" || fail "the unit's ExecStart"
grep -q "^models = /usr/share/scanparse/models" "$dest/etc/scanparse/scanparsed.conf" ||
    fail "the config's models path"
if [ -x /usr/bin/python3 ] && /usr/bin/python3 -c "import zmq, numpy" 2>/dev/null; then
    PYTHONPATH="$dest/usr/lib/python3/dist-packages" PYTHONDONTWRITEBYTECODE=1 /usr/bin/python3 \
        -c "import scanparse_client as sp; assert sp.Client" || fail "import scanparse_client"
fi
if command -v man >/dev/null 2>&1; then
    MANWIDTH=80 man -l "$dest/usr/share/man/man8/scanparsed.8" 2>/dev/null |
        grep -q "queue-length" || fail "man scanparsed"
fi
make -s BUILD="$BUILD" uninstall PREFIX=/usr DESTDIR="$dest" >/dev/null
left=$(cd "$dest" && find . -type f ! -name check.txt | sort)
[ "$left" = "./etc/scanparse/scanparsed.conf" ] ||
    fail "uninstall left: $(echo "$left" | tr '\n' ' ')"

# --- the real prefix: compiled-in defaults, the C library and its example ----------------
make -s BUILD="$BUILD" install PREFIX="$real" SYSCONFDIR="$real/etc" >"$real.log" 2>&1 ||
    { cat "$real.log" >&2; rm -f "$real.log"; fail "make install PREFIX=$real"; }
rm -f "$real.log"
root=$(pwd)
work=$(mktemp -d "$real/work-XXXXXX")   # no models/ or build/ here
cd "$work"
sed '1,/^DATA/d' "$root/tests/data/pcn-partial/chair.pcd" > chair.xyz
"$real/bin/scanparse-local" parse "$root/tests/data/pcn-partial/chair.pcd" --out local \
    >local.txt 2>&1 || { cat local.txt >&2; fail "installed scanparse-local without --models"; }
[ -f local/template.json ] && [ -f local/mesh.ply ] ||
    fail "installed scanparse-local wrote no result folder"
v=$("$real/bin/scanparse-models" info "$real/share/scanparse/models" | sed -n 's/^version: \([^ ]*\).*/\1/p')
[ -n "$v" ] || fail "scanparse-models info on the installed models"
port=$(( 20000 + $$ % 20000 ))
ep="tcp://127.0.0.1:$port"
"$real/bin/scanparsed" --endpoint "$ep" --workers 1 >daemon.log 2>&1 &
pid=$!
"$real/bin/scanparse" ping --endpoint "$ep" --timeout 1 --retries 30 >/dev/null 2>&1 ||
    { cat daemon.log >&2; fail "the installed daemon (no --models) did not answer"; }
grep -q "$real/share/scanparse/models" daemon.log ||
    { cat daemon.log >&2; fail "the installed daemon did not load the installed models"; }
# the README's example, built against the installed tree only
awk '/<!-- example: parse_xyz.c -->/ {on = 1; next} on && /^```c/ {code = 1; next}
     code && /^```/ {exit} code {print}' "$root/README.md" > parse_xyz.c
[ -s parse_xyz.c ] || fail "no C example in the README"
PKG_CONFIG_PATH="$real/lib/pkgconfig" pkg-config --exists scanparse || fail "scanparse.pc"
# shellcheck disable=SC2046
${CC:-cc} -std=c11 -Wall -Wextra -Werror parse_xyz.c -o parse_xyz \
    $(PKG_CONFIG_PATH="$real/lib/pkgconfig" pkg-config --cflags --libs scanparse) ||
    fail "the README's C example does not build against the installed tree"
LD_LIBRARY_PATH="$real/lib" ./parse_xyz chair.xyz "$ep" >example.txt 2>&1 ||
    { cat example.txt daemon.log >&2; fail "the README's C example against the installed daemon"; }
grep -q "parse: .* (chair), 1193 points, .* models $v" example.txt ||
    { cat example.txt >&2; fail "the example's reply: $(cat example.txt)"; }
kill "$pid"
wait "$pid" || fail "the installed daemon did not stop cleanly"
pid=
cd "$root"
make -s BUILD="$BUILD" uninstall PREFIX="$real" SYSCONFDIR="$real/etc" >/dev/null
left=$(cd "$real" && find . -type f ! -path "./work-*" | sort)
[ "$left" = "./etc/scanparse/scanparsed.conf" ] ||
    fail "uninstall of $real left: $(echo "$left" | tr '\n' ' ')"
echo "install: ok ($n listed files, programs run from DESTDIR; under a real prefix the"
echo "  installed daemon and local tool find the installed models, the README's C example"
echo "  builds against the installed tree and parses through the installed daemon)"
