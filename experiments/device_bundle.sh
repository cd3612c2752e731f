#!/usr/bin/env bash
# Packs the Python packages the GPU host lacks, at the versions of requirements/lock.txt, into .dev1/
# .dev2/ ... of this checkout, in the format ../shared/device/setup.sh unpacks on the host (see
# ../shared/device/README.md: carry .devK in K back-to-back `run` calls, each starting
# `source .devK/setup.sh`). GPU figures are then measured on the versions the tests use.
# ../shared/device/bundle.sh itself pins rsl-rl-lib 5.5.1, which the lock replaced, and an extra
# requirement cannot override a pin it already holds (pip: ResolutionImpossible), so this script packs
# the lock's set itself; what it packs is listed in .dev1/versions.txt.
# Usage, from the repo root: bash experiments/device_bundle.sh   (first run ~4 min: compressing warp.so)
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
shared=${ORSO_DEVICE_SHARED:-$root/../shared/device}
cache=${ORSO_BUNDLE_CACHE:-$HOME/.cache/orso-device-bundle-lock}
# What the host image lacks (it has torch, numpy, onnx, matplotlib, tensorboard, rich), with tyro for the CLI.
names=(mujoco mujoco-core mujoco-warp absl-py etils rsl-rl-lib tensordict pyvers gymnasium cloudpickle
       farama-notifications mcap lz4 zstandard foxglove-sdk gitpython gitdb smmap tyro docstring-parser typeguard)
mapfile -t pins < <(python3 -P orso_warp/provenance.py pins "${names[@]}")
warp=$(python3 -P orso_warp/provenance.py pins warp-lang)
rm -rf "$cache/wheels" && mkdir -p "$cache/wheels"   # exactly the lock's wheels, nothing from an earlier set
dl() { python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d "$cache/wheels" "$@"; }
dl "${pins[@]}" "$warp"
wl=$(ls "$cache"/wheels/warp_lang-*.whl)
if [ ! -f "$cache/warp.so.xz" ] || [ "$(cat "$cache/warp.version" 2>/dev/null)" != "$warp" ]; then
  echo "compressing warp.so of $warp (a few minutes, once per warp version)"
  rm -rf "$cache/warp_x" && mkdir -p "$cache/warp_x"
  (cd "$cache/warp_x" && unzip -q "$wl" -x 'warp/bin/warp-clang.so' 'warp/examples/*' \
     && tar czf "$cache/warp_nobin.tgz" --exclude=warp/bin/warp.so warp warp_lang-*.dist-info \
     && xz -T0 -6 -c warp/bin/warp.so > "$cache/warp.so.xz")
  echo "$warp" > "$cache/warp.version"
  rm -rf "$cache/warp_x"
fi
stage=$(mktemp -d); trap 'rm -rf "$stage"' EXIT
mkdir "$stage/b"
for w in "$cache"/wheels/*.whl; do case "$w" in *warp_lang-*) ;; *) cp "$w" "$stage/b/";; esac; done
cp "$cache/warp_nobin.tgz" "$cache/warp.so.xz" "$stage/b/"
tar cf "$stage/bundle.tar" -C "$stage/b" .
rm -rf "$root"/.dev[0-9]
# As few parts as a call can carry (each device call may carry 64 MiB, the working tree that travels with it
# included: every part is a call before the work starts, and the machine stays warm ~30 s between calls)
tree=$(git ls-files -z --cached --others --exclude-standard | xargs -0 stat -c %s 2>/dev/null | awk '{s+=$1} END {print s+0}')
room=$(( 64 * 1048576 - tree - 1048576 ))  # a MiB to spare for what the tree gains before the calls
total=$(stat -c %s "$stage/bundle.tar")
n=$(( (total + room - 1) / room ))
chunk=${ORSO_BUNDLE_CHUNK:-$(( (total + n - 1) / n ))}
split -b "$chunk" -d -a 1 "$stage/bundle.tar" "$stage/part."
n=$(ls "$stage"/part.* | wc -l)
i=1
for p in "$stage"/part.*; do
  mkdir -p "$root/.dev$i"; mv "$p" "$root/.dev$i/bundle.tar.$i"; echo "$n" > "$root/.dev$i/parts"
  cp "$shared/setup.sh" "$root/.dev$i/"
  i=$((i+1))
done
printf '%s\n' "${pins[@]}" "$warp" > "$root/.dev1/versions.txt"
du -sh "$root"/.dev[0-9]
echo "carry .dev1 .. .dev$n in $n back-to-back device calls; each runs: source .devK/setup.sh"
