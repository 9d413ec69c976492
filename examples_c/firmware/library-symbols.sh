#!/bin/sh
# What the betafit library needs from outside its own code in the linked
# firmware, read from the linker's cross-reference table (ld --cref, in the
# map file): every symbol that an object of the library (betafit, core, libm,
# glam, ...; not compiler_builtins) references and that is defined elsewhere,
# with where it was found. Fails when any comes from newlib (libc, libm,
# libnosys, librdimon) or is an allocator or a divide-by-zero trap, and when
# no object of the library is found at all (a renamed archive would otherwise
# pass with nothing checked).
#
# usage: library-symbols.sh MAP
set -eu
map=$1
awk '
function short(f) {
    sub(/^.*\//, "", f)                     # directory
    gsub(/-[0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f]/, "", f)
    gsub(/\.[0-9a-f]+-cgu\.[0-9]+\.rcgu\.o(\.rcgu\.o)?/, "", f)
    return f
}
function in_library(f) { return f ~ /libbetafit_ffi\.a\(/ && f !~ /compiler_builtins/ }
function origin(f) {
    if (f ~ /libbetafit_ffi\.a\(.*compiler_builtins/) return "compiler_builtins (inside libbetafit_ffi.a)"
    if (f ~ /libgcc\.a/) return "libgcc.a"
    if (f ~ /lib(c|c_nano|g|g_nano|m|nosys|rdimon[a-z_-]*)\.a/) return "NEWLIB " short(f)
    if (f == "") return "UNDEFINED"
    return "firmware " short(f)
}
/^Cross Reference Table/ { table = 1; next }
!table { next }
/^Symbol[ \t]+File/ { next }
/^[^ \t]/ { sym = $1; def = (NF >= 2) ? $2 : ""; pending = (NF < 2); next }
/^[ \t]+[^ \t]/ {
    if (pending) { def = $1; pending = 0; next }
    if (in_library($1) && !in_library(def) && !(sym in seen)) {
        seen[sym] = 1
        from[sym] = origin(def)
        n++; order[n] = sym
    }
}
END {
    bad = 0
    printf "%-32s %s\n", "symbol needed by the library", "found in"
    for (i = 1; i <= n; i++) {
        s = order[i]
        flag = ""
        if (from[s] ~ /^(NEWLIB|UNDEFINED)/ || s ~ /^(malloc|free|calloc|realloc|_sbrk|abort|__aeabi_idiv0|__aeabi_ldiv0)$/) {
            flag = "   <-- not allowed"; bad = 1
        }
        printf "%-32s %s%s\n", s, from[s], flag
    }
    printf "%d symbols; %s\n", n, bad ? "FAIL: the library needs newlib, an allocator or a trap" : "none from newlib, no allocator, no divide-by-zero trap"
    if (n == 0) { print "FAIL: no symbol of libbetafit_ffi.a found in the map (renamed archive?)"; bad = 1 }
    exit bad
}' "$map"
