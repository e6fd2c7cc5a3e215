#!/usr/bin/env bash
# Plans the paper cases 1-4 x seeds 0-2 and exports them for every vehicle profile into DIR,
# then prints one sha256 per file, so two trees can be compared bit for bit:
#   tools/golden_plans.sh /tmp/before > before.txt; ...; tools/golden_plans.sh /tmp/after > after.txt
# plan.json records the scenario's absolute path, so run both from the same checkout path; its
# summary.optimizer_s and summary.kernel_load_s (wall times) are left out of the hash.
set -euo pipefail
out=${1:?usage: golden_plans.sh DIR}
here=$(cd "$(dirname "$0")/.." && pwd)
for c in 1 2 3 4; do
  for s in 0 1 2; do
    d="$out/c${c}s${s}"
    uavmission plan "$here/missions/paper-case$c.toml" -o "$d" --seed "$s" -q >/dev/null
    for v in px4-fixedwing arducopter; do
      uavmission export "$d" --vehicle "$v" --takeoff -o "$d/$v" -q >/dev/null
    done
  done
done
cd "$out"
for f in $(find . -type f ! -name '*.png' | sort); do
  if [ "$(basename "$f")" = plan.json ]; then
    printf '%s  %s\n' "$(python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); [d["summary"].pop(k,None) for k in ("optimizer_s","kernel_load_s")]; print(json.dumps(d,sort_keys=True))' "$f" | sha256sum | cut -d' ' -f1)" "$f"
  else
    sha256sum "$f"
  fi
done
