#!/usr/bin/env bash
# Debian packages the project needs, installed only where missing (run as root).
# With --benchmark, also the reference tools of benchmarks/ (CalculiX).
set -euo pipefail
missing=()
command -v redis-server >/dev/null || missing+=(redis-server)
command -v pg_ctlcluster >/dev/null || missing+=(postgresql)
ldconfig -p | grep -q 'libGL.so.1' || missing+=(libgl1)
ldconfig -p | grep -q 'libgomp.so.1' || missing+=(libgomp1)
command -v gmshToFoam >/dev/null || missing+=(openfoam)  # gmshToFoam, checkMesh, simpleFoam
if [ "${1:-}" = "--benchmark" ]; then  # reference tools the benchmarks compare against
  command -v ccx >/dev/null || missing+=(calculix-ccx)
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
