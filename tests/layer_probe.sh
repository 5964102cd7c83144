#!/bin/sh
# tests/layer_probe.sh forbidden|allowed LAYER:HEADER HEADER CC FLAGS... - compiles a probe
# that includes HEADER with one layer's flags (make check-layers passes them). A forbidden
# arrow must fail, and fail because HEADER is not found (not for a broken command line);
# an allowed one must compile. Prints what went wrong and exits 1, else exits 0 quietly.
set -u
want=$1 pair=$2 header=$3
shift 3
err=$(printf '#include "%s"\nint sp_layer_probe(void);\nint sp_layer_probe(void) { return 0; }\n' \
    "$header" | "$@" -fsyntax-only -x c - 2>&1)
rc=$?
case $want in
forbidden)
    if [ $rc -eq 0 ]; then
        echo "check-layers: $pair compiles: a forbidden arrow is open (see the layer flags in the Makefile)"
        exit 1
    fi
    case $err in
    *"$header: No such file"*) exit 0 ;;
    esac
    echo "check-layers: $pair failed, but not for its include:"
    echo "$err"
    exit 1 ;;
allowed)
    [ $rc -eq 0 ] && exit 0
    echo "check-layers: $pair must compile and does not:"
    echo "$err"
    exit 1 ;;
esac
echo "tests/layer_probe.sh: first argument must be forbidden or allowed" >&2
exit 2
