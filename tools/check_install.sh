#!/usr/bin/env bash
# The installed package works outside the checkout: `pip install .` (not editable) into a
# fresh venv, then run a scenario copied to another folder that names the paper's arm
# (models/planar_8link.urdf is generated for an installed package). Used by .ci/run.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-python3}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$python" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet --upgrade pip
# A copy of the sources (the files git tracks or would), so that no build/ or egg-info
# lands in the checkout.
mkdir "$tmp/src"
(cd "$repo" && git ls-files -co --exclude-standard | tar -c -T -) | tar -x -C "$tmp/src"
"$tmp/venv/bin/python" -m pip install --quiet "$tmp/src"
mkdir "$tmp/elsewhere"
cp "$repo/scenarios/paper_fig2_3.yaml" "$tmp/elsewhere/"
cd "$tmp/elsewhere"
XDG_CACHE_HOME="$tmp/cache" "$tmp/venv/bin/drake-imp" run paper_fig2_3.yaml --case proposed \
    --duration 0.3 --out "$tmp/elsewhere/out" --quiet
test -f "$tmp/elsewhere/out/metrics.json"
test -f "$tmp/cache/drake_imp/planar_8link.urdf"
"$tmp/venv/bin/drake-imp" schema > "$tmp/scenario.schema.json"
"$tmp/venv/bin/python" - "$tmp/scenario.schema.json" <<'PY'
import drake_imp, json, pathlib, sys
assert "site-packages" in str(pathlib.Path(drake_imp.__file__)), drake_imp.__file__
# the package carries its JSON Schemas, and the CLI prints the same (descriptions included:
# the attribute docstrings are read from the installed sources)
shipped = pathlib.Path(drake_imp.__file__).parent / "schemas" / "scenario.schema.json"
assert json.loads(shipped.read_text()) == json.loads(pathlib.Path(sys.argv[1]).read_text())
print("installed package OK:", drake_imp.__file__)
PY
