#!/usr/bin/env bash
# Run `sgcmg bench` and keep its JSON under benchmarks/results/, named by date, host and mode.
#
#   benchmarks/run.sh            # full benchmark (a few minutes)
#   benchmarks/run.sh --quick    # short version (about 80 s)
#
# Run it on a quiet machine: every figure is a median over repetitions with its min and max,
# but other load on the cores still lowers the medians.  Progress goes to stderr.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
mode="full"
for a in "$@"; do [[ "$a" == "--quick" ]] && mode="quick"; done
mkdir -p "$here/results"
out="$here/results/bench-$(date -u +%Y%m%dT%H%M%SZ)-$(hostname -s 2>/dev/null || echo host)-$mode.json"
if command -v sgcmg >/dev/null 2>&1; then
    sgcmg bench "$@" > "$out.tmp"
else
    python -m sgcmg bench "$@" > "$out.tmp"
fi
mv "$out.tmp" "$out"
echo "saved $out" >&2
python - "$out" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
for name, t in r["targets"].items():
    v = t["value"]
    print(f"{name:36s} {('%.4g' % v) if v is not None else 'n/a':>12s}  target {t['target']:>10s}  "
          f"{'PASS' if t['pass'] else 'FAIL'}", file=sys.stderr)
PY
