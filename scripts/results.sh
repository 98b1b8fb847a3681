#!/usr/bin/env bash
# Reproduces the README's results table: every scenario through sm-batch, one line each.
# Usage: scripts/results.sh [OUT_ROOT]   (default runs/results). Takes ~15 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
root="${1:-runs/results}"
cargo build --release --quiet --bin sm-batch
bin=./target/release/sm-batch
run() { # name config mapper sets...
  local name=$1 config=$2 mapper=$3; shift 3
  local args=()
  for s in "$@"; do args+=(--set "$s"); done
  "$bin" --config "$config" --out "$root/$name" --mapper "$mapper" --quiet "${args[@]}" > "$root/$name.txt" 2>&1 || { echo "| $name | failed: $(tail -1 "$root/$name.txt") |"; return; }
  python3 - "$root/$name/metrics.json" "$name" <<'PY'
import json, sys
m = json.load(open(sys.argv[1])); e = m["embedding"]; p = m.get("plan") or {}
t = m["timings_s"]
print(f'| {sys.argv[2]} | {m["samples"]:.0e} | {m["contacts"]} | {m["kernel_sets"]} | {m["delta"]:.4f} | '
      f'{e["method"]} {e["trustworthiness"]:.4f} / {e["continuity"]:.4f} | {e["residual_rms_over_size"]:.3f} | '
      f'{m["intrinsic_dimension"]:.2f} ({m["intrinsic_dimension_truth"]:.2f}) | '
      f'{100*p.get("contact_fraction",0):.0f}% {p.get("max_step_mm",0):.1f} mm {"yes" if p.get("reached") else "no"} | '
      f'{t.get("total_agent",0):.1f} s, {m["peak_memory_mib"]:.0f} MiB |')
PY
}
mkdir -p "$root"
echo "| scenario | samples | contacts | sets | delta | embedding T / C | residual / d_body | dim rho~ (truth) | plan: contact, largest step, reached | time, memory |"
echo "|---|---|---|---|---|---|---|---|---|---|"
run sphere-1e7 config/sphere-one-finger.toml batch explore.steps=100000
run sphere-1e7-online config/sphere-one-finger.toml online explore.steps=100000
run sphere-1e7-published config/sphere-one-finger.toml batch explore.steps=100000 'plan.variant="published"'
run cube-1e7 config/cube-one-finger.toml batch explore.steps=100000
run cube-1e7-online config/cube-one-finger.toml online explore.steps=100000
run sphere-1e8 config/sphere-one-finger.toml batch
run sphere-1e8-skin0.5 config/sphere-one-finger.toml batch body.skin=0.5
run paper-sphere-1e7 config/paper/sphere-one-finger.toml batch explore.steps=100000
run paper-cube-1e7 config/paper/cube-one-finger.toml batch explore.steps=100000
run sphere-two-1e9 config/sphere-two-fingers.toml batch
run sphere-two-1e9-online config/sphere-two-fingers.toml online
run cube-two-1e9 config/cube-two-fingers.toml batch
run cube-two-1e9-no-practice config/cube-two-fingers.toml batch plan.practice_moves=0
# Practice before the reported move (plan.practice_moves; README, Planning).
run cube-1e7-practice300 config/cube-one-finger.toml batch explore.steps=100000 plan.practice_moves=300
run sphere-1e8-skin0.5-practice2000 config/sphere-one-finger.toml batch body.skin=0.5 plan.practice_moves=2000
# Scenarios written in the schema that are not ours: another cube, another gain and arm, and a
# smaller sphere with an explicit field layout, a thinner skin and other link lengths.
run schema-cube-moved-1e7 config/cube-one-finger.toml batch explore.steps=100000 'body.center=[80.0, -30.0, 60.0]' body.size=120.0 body.skin=4.0
run schema-sphere-k10-shoulder30-1e7 config/sphere-one-finger.toml batch explore.steps=100000 body.gain=10.0 arm.shoulder_height=30.0
run schema-sphere-k10-shoulder30-1e8 config/sphere-one-finger.toml batch body.gain=10.0 arm.shoulder_height=30.0
small_sphere=(body.size=80.0 'body.center=[-20.0, 60.0, 140.0]' body.gain=8.0 body.skin=2.0 arm.upper_arm=110.0 arm.forearm=80.0 arm.tool=35.0
  'body.fields=[[0.0, 0.0, 40.0], [0.0, 0.0, -40.0], [37.08, 0.0, 15.0], [0.0, 37.08, 15.0], [-37.08, 0.0, 15.0], [0.0, -37.08, 15.0], [26.22, 26.22, -15.0], [-26.22, 26.22, -15.0], [-26.22, -26.22, -15.0], [26.22, -26.22, -15.0]]')
run schema-small-sphere-10-fields-1e7 config/sphere-one-finger.toml batch explore.steps=100000 "${small_sphere[@]}"
run schema-small-sphere-10-fields-1e8 config/sphere-one-finger.toml batch "${small_sphere[@]}"
