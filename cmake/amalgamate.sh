#!/bin/sh
# amalgamate.sh CSRC GEN OUT: write the whole crane-hinf C library as one source
# file and one header (SQLite-style amalgamation, for firmware builds that take a
# single file):
#   OUT/crane_hinf_amalgamated.h  the public headers (crane_version.h, crane_hinf.h,
#                                 crane_hkf.h, crane_dhkf.h, crane_sim.h, crane_abi.h) and the
#                                 generated model's header crane_model.h
#   OUT/crane_hinf_amalgamated.c  crane_model.c, crane_kf_core.h and csrc/*.c
# Local #include "..." lines are dropped (everything is inlined once, in order).
# Each csrc/*.c keeps its file-local names: its static functions and objects are
# renamed crane_amalg_<file>_<name> by a #define before the file (#undef after),
# and the macros it defines are #undef-ed after it, so two files may both have a
# static predict_into() or a #define N. Needs only a POSIX shell, sed and awk.
# Used by csrc/Makefile (make amalgamation); the output is never committed.
set -eu
CSRC=$1
GEN=$2
OUT=$3
mkdir -p "$OUT"
H="$OUT/crane_hinf_amalgamated.h"
C="$OUT/crane_hinf_amalgamated.c"
VERSION=$(awk '/^#define CRANE_HINF_VERSION_STRING /{gsub(/"/, "", $3); print $3}' \
          "$CSRC/crane_version.h")

strip_local_includes() {
    sed -e '/^#include "[^"]*"/d' "$1"
}

{
    echo "/* crane_hinf_amalgamated.h: crane-hinf $VERSION C library, all public headers in"
    echo " * one file (written by cmake/amalgamate.sh; do not edit, regenerate). */"
    echo "#ifndef CRANE_HINF_AMALGAMATED_H"
    echo "#define CRANE_HINF_AMALGAMATED_H"
    for f in "$CSRC/crane_version.h" "$CSRC/crane_hinf.h" "$CSRC/crane_hkf.h" \
             "$CSRC/crane_dhkf.h" "$CSRC/crane_sim.h" "$CSRC/crane_abi.h" "$GEN/crane_model.h"; do
        echo "/* ===== $(basename "$f") ===== */"
        strip_local_includes "$f"
    done
    echo "#endif /* CRANE_HINF_AMALGAMATED_H */"
} > "$H.tmp"

{
    echo "/* crane_hinf_amalgamated.c: crane-hinf $VERSION C library in one file (written by"
    echo " * cmake/amalgamate.sh from csrc/ and generated/c/; do not edit, regenerate)."
    echo " * Compile: cc -std=c99 -O2 -c crane_hinf_amalgamated.c; link with -lm. */"
    echo '#include "crane_hinf_amalgamated.h"'
    echo "/* ===== crane_model.c (generated) ===== */"
    strip_local_includes "$GEN/crane_model.c"
    echo "/* ===== crane_kf_core.h (internal) ===== */"
    strip_local_includes "$CSRC/crane_kf_core.h"
    for f in "$CSRC"/crane_*.c; do
        tag=$(basename "$f" .c | sed 's/^crane_//')
        statics=$(awk '/^static[ \t]/ {
                           line = $0; sub(/[(\[=;].*/, "", line);
                           n = split(line, w, /[ \t*]+/); print w[n] }' "$f" | sort -u)
        macros=$(sed -n 's/^#[ \t]*define[ \t]\{1,\}\([A-Za-z_][A-Za-z0-9_]*\).*/\1/p' "$f" \
                 | sort -u)
        echo "/* ===== $(basename "$f") ===== */"
        for s in $statics; do echo "#define $s crane_amalg_${tag}_$s"; done
        strip_local_includes "$f"
        for s in $statics $macros; do echo "#undef $s"; done
    done
} > "$C.tmp"
mv "$H.tmp" "$H"
mv "$C.tmp" "$C"
echo "wrote $C and $H"
