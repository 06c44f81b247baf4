#!/usr/bin/env bash
# Smoke test of the wheel as a user gets it: build the wheel from a clean copy of this tree, install
# it with its dependencies (from PyPI, through pip's cache) into a fresh venv, and run the shipped
# commands from an unrelated empty folder. Fails (non-zero exit, the reason on stderr) when the
# wheel lacks the compiled core or the package data, or a command fails or prints the wrong thing.
#
#   bash tools/wheel_smoke.sh [WORK_DIR]     # WORK_DIR is kept when given, removed otherwise
#
# PYTHON (default python3, >= 3.11) builds the venv.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
if [ $# -ge 1 ]; then
  work="$1"
  mkdir -p "$work"
else
  work="$(mktemp -d)"
  trap 'rm -rf "$work"' EXIT
fi
fail() { echo "wheel_smoke: $*" >&2; exit 1; }
step() { echo "+ $*"; }

# 1. the source as committed or about to be (tracked and unignored files): no build products of
#    the working tree (its compiled wbc/_fused*.so is ignored and not copied)
src="$work/src"
rm -rf "$src" && mkdir -p "$src"
(cd "$here" && git ls-files -z --cached --others --exclude-standard | while IFS= read -r -d '' f; do
  [ -e "$f" ] && printf '%s\0' "$f"
done | xargs -0 cp --parents -t "$src")

# 2. the wheel (build isolation: setuptools, Cython and NumPy from PyPI or pip's cache)
step "$python -m venv $work/venv"
rm -rf "$work/venv" "$work/dist"
"$python" -m venv "$work/venv"
pip="$work/venv/bin/pip"
"$pip" install -q --disable-pip-version-check --upgrade pip 2> "$work/pip.log" || fail "pip: $(cat "$work/pip.log")"
step "pip wheel --no-deps $src"
"$pip" wheel --disable-pip-version-check --no-deps -w "$work/dist" "$src" > "$work/build.log" 2>&1 ||
  fail "the wheel did not build: $(tail -n 40 "$work/build.log")"
wheel="$(ls "$work"/dist/wbc-*.whl)"
echo "wheel: $(basename "$wheel")"
unzip -Z1 "$wheel" > "$work/wheel-files.txt"
grep -q '^wbc/_fused\..*\.so$' "$work/wheel-files.txt" || fail "the compiled core wbc/_fused*.so is not in $wheel"
grep -q '^wbc/util/_blas_guard\..*\.so$' "$work/wheel-files.txt" || fail "the compiled BLAS guard wbc/util/_blas_guard*.so is not in $wheel"
for f in robots/space_arm.urdf robots/humanoid.urdf scenarios/space_arm_reach.toml; do
  grep -qx "wbc/data/$f" "$work/wheel-files.txt" || fail "the shipped wbc/data/$f is not in $wheel"
done

# 3. installed with its dependencies, as a user would
step "pip install $(basename "$wheel")"
"$pip" install --disable-pip-version-check "$wheel" > "$work/install.log" 2>&1 ||
  fail "the wheel did not install: $(tail -n 40 "$work/install.log")"

# 4. the commands, from a folder that is neither the source tree nor the venv
run="$work/elsewhere"
rm -rf "$run" && mkdir -p "$run"
cd "$run"
wbc="$work/venv/bin/wbc"
py="$work/venv/bin/python"
check() {  # check NAME PATTERN...: every pattern is in the output of the last command
  local name="$1"
  shift
  for pattern in "$@"; do
    grep -q -- "$pattern" "$run/$name.out" || fail "'$name' printed no '$pattern':
$(cat "$run/$name.out")"
  done
}

step "python -c 'import wbc._native'"
env -u PYTHONPATH "$py" -c "
import pathlib, sys, wbc, wbc._native as n
where = pathlib.Path(wbc.__file__).resolve()
assert pathlib.Path(sys.prefix).resolve() in where.parents, f'wbc imported from {where}, not the venv'
assert n.COMPILED, 'wbc._native.COMPILED is False in the installed wheel'
print('wbc', where.parent, 'compiled core:', n.COMPILED)
" > "$run/native.out" || fail "the installed package: $(cat "$run/native.out")"
check native "compiled core: True"

for cmd in "robots" "scenarios" "demo --quiet" "audit --robots 5 --quiet"; do
  name="${cmd%% *}"
  step "wbc $cmd"
  env -u PYTHONPATH "$wbc" $cmd > "$run/$name.out" 2> "$run/$name.err" ||
    fail "'wbc $cmd' exited $?: $(cat "$run/$name.err")"
  if grep -q Traceback "$run/$name.err"; then fail "'wbc $cmd' printed a traceback: $(cat "$run/$name.err")"; fi
done
check robots two_mass planar_space_robot space_arm dual_arm_satellite humanoid fixed_arm
check scenarios space_arm_reach humanoid_standing_push two_mass_force
check demo generalized_transpose ideal qp "recording: logs/space_arm_reach-compare-"
recording="$(sed -n 's/^recording: //p' "$run/demo.out")"
[ -s "$run/$recording" ] || fail "the demo's recording $recording is missing or empty"
check audit "| claim" "holds" "Eq. 36"
echo "wheel_smoke: passed ($(basename "$wheel"), commands run in $run)"
