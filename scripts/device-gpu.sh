#!/usr/bin/env bash
# The GPU backend's timings on a lent device machine (issue #11), one command, ~5 minutes:
#   run: scripts/device-gpu.sh        (carry target/release/pericloth built with --features gpu)
# Each case runs on the GPU and on the CPU (all cores) in the same call, so the ratio is of one
# machine; JSON lines (bench --json) go to $OUT/bench.jsonl, the log to stdout. A case that
# the GPU does not run yet (obstacles, self-contact) is reported as such, not timed.
set -uo pipefail
B=${PERICLOTH:-target/release/pericloth}
OUT=${OUT:-out/device}
mkdir -p "$OUT"
# Carry with the binary (`run`'s carry): target/release/pericloth and, where the device may
# lack the Vulkan loader, target/vulkan/ with this machine's loader:
#   mkdir -p target/vulkan && cp /usr/lib/x86_64-linux-gnu/libvulkan.so.1* target/vulkan/
[ -d target/vulkan ] && export LD_LIBRARY_PATH="$PWD/target/vulkan${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || true)
ls /usr/share/vulkan/icd.d /etc/vulkan/icd.d 2>/dev/null || echo "no Vulkan ICD directory"
ldconfig -p 2>/dev/null | grep -m1 libvulkan || echo "no libvulkan in ldconfig"
# an NVIDIA driver without its Vulkan ICD file: point the loader at the driver's library
if ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
  lib=$(ldconfig -p 2>/dev/null | awk '/libGLX_nvidia.so.0/ {print $NF; exit}')
  if [ -n "$lib" ]; then
    printf '{"file_format_version":"1.0.0","ICD":{"library_path":"%s","api_version":"1.3"}}\n' \
      "$lib" >"$OUT/nvidia_icd.json"
    export VK_ICD_FILENAMES="$OUT/nvidia_icd.json"
    echo "using $VK_ICD_FILENAMES -> $lib"
  fi
fi
contact_free=(--set solver.method=ppd --set solver.contact.enabled=false)
cases=(
  "hanging-cloth paper 5"                                  # Table 1: 14.4K vertices, h = 1e-4
  "hanging-cloth paper 2 membrane.mesh.resolution=[400,400]"   # 160K vertices
)
for c in "${cases[@]}"; do
  read -r scene quality frames extra <<<"$c"
  sets=("${contact_free[@]}")
  [ -n "${extra:-}" ] && sets+=(--set "$extra")
  for backend in gpu cpu; do
    echo "== $scene $quality ${extra:-} --backend $backend"
    timeout 150 "$B" bench --scene "$scene" --quality "$quality" "${sets[@]}" \
      --frames "$frames" --backend "$backend" --json | tee -a "$OUT/bench.jsonl"
  done
done
# the paper's GPU scenes (skirt, dress): not on the GPU yet; this prints the error that says why
"$B" bench --scene skirt --quality paper --frames 1 --backend gpu 2>&1 | tail -1
