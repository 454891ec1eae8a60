#!/usr/bin/env bash
# Make sure a libLLVM newer than 15 is present for Dr.Jit's LLVM backend.
# drjit >= 1.0 needs it: with LLVM 15 the first kernel dies with
# "LLVM ERROR: Cannot select: ... fminimum". Debian 12 ships libllvm19 in its archive.
# Installs with apt only when none is found; prints the library it settled on.
set -euo pipefail

find_llvm() {
    # Newest libLLVM-N.so* with N > 15 that the dynamic linker knows, or in the usual dirs.
    { ldconfig -p 2>/dev/null | awk '{print $NF}'; \
      ls /usr/lib/x86_64-linux-gnu/libLLVM*.so* /usr/lib/aarch64-linux-gnu/libLLVM*.so* \
         /usr/lib/llvm-*/lib/libLLVM*.so* 2>/dev/null || true; } \
    | grep -E 'libLLVM(-|\.so\.)[0-9]+' \
    | while read -r lib; do
        ver=$(basename "$lib" | sed -E 's/^libLLVM-?([0-9]+).*/\1/; s/^libLLVM\.so\.([0-9]+).*/\1/')
        if [ -n "$ver" ] && [ "$ver" -gt 15 ] && [ -e "$lib" ]; then echo "$ver $lib"; fi
      done | sort -n -r | head -n 1 | cut -d' ' -f2
}

if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -e "${DRJIT_LIBLLVM_PATH}" ]; then
    exit 0
fi
lib=$(find_llvm || true)
if [ -z "$lib" ]; then
    if [ "$(id -u)" -ne 0 ]; then
        echo "error: no libLLVM newer than 15 found; install one (Debian 12: apt-get install libllvm19)" >&2
        exit 1
    fi
    echo "installing libllvm19 for Dr.Jit's LLVM backend (apt-get)..." >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq libllvm19 >/dev/null
    lib=$(find_llvm || true)
    if [ -z "$lib" ]; then
        echo "error: libllvm19 installed but no libLLVM newer than 15 found" >&2
        exit 1
    fi
fi
