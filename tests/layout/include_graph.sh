#!/bin/bash
# The include graph of each library folder has no cycle: a unit (NAME.h + NAME.cc) may
# include another unit's header only if that unit does not, directly or through others,
# include its own. Edges go from a unit to each project header it includes; tsort fails on
# a loop and names it.
#
#   include_graph.sh SOURCE_DIR
set -euo pipefail
root=$1
status=0
for dir in server/engine server/service; do
    edges=$(
        for f in "$root/$dir"/*.h "$root/$dir"/*.cc; do
            unit=$(basename "${f%.*}")
            grep -oE '#include "(engine|service)/[a-z_]+\.h"' "$f" |
                sed -E 's|.*/([a-z_]+)\.h"|\1|' |
                while read -r dep; do
                    [ "$dep" = "$unit" ] || echo "$unit $dep"
                done
        done
    )
    if ! out=$(printf '%s\n' "$edges" | tsort 2>&1 >/dev/null) || [ -n "$out" ]; then
        echo "FAIL: $dir: the include graph has a cycle:" >&2
        echo "$out" >&2
        status=1
    else
        echo "ok: $dir: $(printf '%s\n' "$edges" | wc -l) include edges, no cycle"
    fi
done
exit $status
