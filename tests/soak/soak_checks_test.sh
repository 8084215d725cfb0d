#!/bin/bash
# The soak's checks can fail: radiosity-soak against a server that dies in the middle of
# the run must exit 1 and name the crash, and bad flags must exit 2 naming the flag.
#   soak_checks_test.sh RADIOSITY_SOAK RADIOSITY_SERVER WORK_DIR
set -u
soak=$1
server=$2
work=$3
[ -n "$work" ] || exit 2
rm -rf "$work"
mkdir -p "$work"
fail() {
    echo "FAIL: $*"
    exit 1
}

# A server that is killed 6 s after it starts; the wrapper exits as it did. SIGKILL, not
# SIGSEGV: under ASan the runtime catches SIGSEGV and exits 1, and no handler sees SIGKILL,
# so the exit status is the same in every build.
cat > "$work/crashing-server" <<WRAPPER
#!/bin/bash
"$server" "\$@" &
pid=\$!
sleep 6
kill -KILL \$pid
wait \$pid
WRAPPER
chmod +x "$work/crashing-server"
out=$("$soak" --duration 20 --warmup 2 --phase 2 --stall 0.5 --solves 1 --watchers 4 \
    --server-bin "$work/crashing-server" --server-log "$work/crash.log" 2>&1)
rc=$?
echo "$out" | tail -20
[ $rc -eq 1 ] || fail "a crashed server gave exit status $rc, not 1"
grep -q '^  server crashed (exit status 137)' <<<"$out" ||
    fail "the summary does not name the crash"
grep -q '"pass":false' <<<"$out" || fail "the JSON line does not say it failed"

out=$("$soak" --mix 1,2 2>&1)
rc=$?
[ $rc -eq 2 ] || fail "--mix 1,2 gave exit status $rc, not 2"
grep -q -- '--mix' <<<"$out" || fail "the error does not name --mix: $out"
out=$("$soak" --duration 10 --warmup 10 2>&1)
rc=$?
[ $rc -eq 2 ] || fail "--warmup 10 --duration 10 gave exit status $rc, not 2"
grep -q -- '--warmup' <<<"$out" || fail "the error does not name --warmup: $out"
out=$("$soak" --duration 6 --server-bin "$work/no-such-server" \
    --server-log "$work/none.log" 2>&1)
rc=$?
[ $rc -eq 1 ] || fail "a server that cannot start gave exit status $rc, not 1"
grep -q 'no-such-server' <<<"$out" || fail "the error does not name the binary: $out"
echo "PASS"
