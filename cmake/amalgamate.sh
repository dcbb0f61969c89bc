#!/bin/sh
# amalgamate.sh CSRC GEN OUT: write the whole crane-hinf C library as one source
# file and one header (SQLite-style amalgamation, for firmware builds that take a
# single file):
#   OUT/crane_hinf_amalgamated.h  the public headers (CRANE_PUBLIC_HDRS of csrc/files.mk)
#                                 and the generated model's header crane_model.h
#   OUT/crane_hinf_amalgamated.c  crane_model.c, the internal headers and the library's
#                                 sources (CRANE_INTERNAL_HDRS, CRANE_LIB_SRCS)
# Local #include "..." lines are dropped (everything is inlined once, in order).
# Each csrc/*.c keeps its file-local names: its static functions and objects are
# renamed crane_amalg_<file>_<name> by a #define before the file (#undef after),
# and the macros it defines are #undef-ed after it, so two files may both have a
# static predict_into() or a #define N. Needs only a POSIX shell, sed and awk.
# Compiled with csrc/flags.mk's CRANE_FLOAT32 flags the same two files are the
# single-precision library: the generated model in float (casadi_real and the libm
# renames of CRANE_FLOAT32_HDRS, inlined under #ifdef CRANE_FLOAT32) and the
# double-only files (CRANE_DOUBLE_ONLY) left out by #ifndef CRANE_FLOAT32.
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

# the library's files: csrc/files.mk, the one list
files_of() {
    sed -n "s/^CRANE_$1 *:= *//p" "$CSRC/files.mk"
}
PUBLIC_HDRS=$(files_of PUBLIC_HDRS)
INTERNAL_HDRS=$(files_of INTERNAL_HDRS)
LIB_SRCS=$(files_of LIB_SRCS)
FLOAT32_HDRS=$(files_of FLOAT32_HDRS)
DOUBLE_ONLY=$(files_of DOUBLE_ONLY)
if [ -z "$PUBLIC_HDRS" ] || [ -z "$LIB_SRCS" ]; then
    echo "amalgamate.sh: $CSRC/files.mk: CRANE_PUBLIC_HDRS / CRANE_LIB_SRCS not found" >&2
    exit 1
fi

strip_local_includes() {
    sed -e '/^#include "[^"]*"/d' "$1"
}

# a file's text; a double-only one inside #ifndef CRANE_FLOAT32
emit() {
    case " $DOUBLE_ONLY " in
        *" $(basename "$1") "*)
            echo "#ifndef CRANE_FLOAT32 /* double only (CRANE_DOUBLE_ONLY) */"
            strip_local_includes "$1"
            echo "#endif /* CRANE_FLOAT32 */" ;;
        *) strip_local_includes "$1" ;;
    esac
}

{
    echo "/* crane_hinf_amalgamated.h: crane-hinf $VERSION C library, all public headers in"
    echo " * one file (written by cmake/amalgamate.sh; do not edit, regenerate). */"
    echo "#ifndef CRANE_HINF_AMALGAMATED_H"
    echo "#define CRANE_HINF_AMALGAMATED_H"
    echo "#if defined(CRANE_FLOAT32) && !defined(casadi_real)"
    echo "#define casadi_real float /* the generated model in the library's precision */"
    echo "#endif"
    for h in $PUBLIC_HDRS; do
        echo "/* ===== $h ===== */"
        emit "$CSRC/$h"
    done
    echo "/* ===== crane_model.h (generated) ===== */"
    strip_local_includes "$GEN/crane_model.h"
    echo "#endif /* CRANE_HINF_AMALGAMATED_H */"
} > "$H.tmp"

{
    echo "/* crane_hinf_amalgamated.c: crane-hinf $VERSION C library in one file (written by"
    echo " * cmake/amalgamate.sh from csrc/ and generated/c/; do not edit, regenerate)."
    echo " * Compile: cc -std=c99 -O2 -c crane_hinf_amalgamated.c; link with -lm. The"
    echo " * single-precision library: add csrc/flags.mk's CRANE_FLOAT32 flags (GCC). */"
    echo '#include "crane_hinf_amalgamated.h"'
    echo "#ifdef CRANE_FLOAT32"
    for h in $FLOAT32_HDRS; do
        echo "/* ===== $h (the model's libm in float) ===== */"
        strip_local_includes "$CSRC/$h"
    done
    echo "#endif"
    echo "/* ===== crane_model.c (generated) ===== */"
    strip_local_includes "$GEN/crane_model.c"
    echo "#ifdef CRANE_FLOAT32"
    for h in $FLOAT32_HDRS; do
        sed -n 's/^#[ \t]*define[ \t]\{1,\}\([a-z][a-z0-9_]*\)[ \t].*/#undef \1/p' "$CSRC/$h"
    done
    echo "#endif"
    for h in $INTERNAL_HDRS; do
        echo "/* ===== $h (internal) ===== */"
        strip_local_includes "$CSRC/$h"
    done
    for s in $LIB_SRCS; do
        f="$CSRC/$s"
        tag=$(basename "$f" .c | sed 's/^crane_//')
        statics=$(awk '/^static[ \t]/ {
                           line = $0; sub(/[(\[=;].*/, "", line);
                           n = split(line, w, /[ \t*]+/); print w[n] }' "$f" | sort -u)
        macros=$(sed -n 's/^#[ \t]*define[ \t]\{1,\}\([A-Za-z_][A-Za-z0-9_]*\).*/\1/p' "$f" \
                 | sort -u)
        echo "/* ===== $(basename "$f") ===== */"
        for s in $statics; do echo "#define $s crane_amalg_${tag}_$s"; done
        emit "$f"
        for s in $statics $macros; do echo "#undef $s"; done
    done
} > "$C.tmp"
mv "$H.tmp" "$H"
mv "$C.tmp" "$C"
echo "wrote $C and $H"
