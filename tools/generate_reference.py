"""Write the generated reference: the package's JSON Schemas (drake_imp/schemas/) and the
docs' key and command-line references (docs/reference/). ``make reference`` runs it; a test
fails when a shipped file is stale.

    python tools/generate_reference.py [--check]
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def tutorial_page() -> str:
    """docs/tutorial.md: the notebook's cells as a page (markdown as it is, code fenced)."""
    nb = json.loads((ROOT / "notebooks" / "tutorial.ipynb").read_text())
    out = ["<!-- generated from notebooks/tutorial.ipynb by tools/generate_reference.py -->",
           "", "!!! note \"Run it\"", "    This page is `notebooks/tutorial.ipynb` without its "
           "outputs. Run it: `.venv/bin/pip install notebook`, then `make notebook` (the tests "
           "run it top to bottom, about 30 s).", ""]
    for cell in nb["cells"]:
        text = "".join(cell["source"]).rstrip()
        out += [text, ""] if cell["cell_type"] == "markdown" else ["```python", text, "```", ""]
    return "\n".join(out).rstrip() + "\n"


def generated() -> dict:
    """{path relative to the repo: text} of every generated file."""
    from drake_imp.apps.cli_reference import cli_reference
    from drake_imp.sim.schema_doc import dumps, scenario_json_schema, scenario_reference
    from drake_imp.studies.schema import study_json_schema, study_reference
    return {
        "drake_imp/schemas/scenario.schema.json": dumps(scenario_json_schema()),
        "drake_imp/schemas/study.schema.json": dumps(study_json_schema()),
        "docs/reference/scenario.md": scenario_reference(),
        "docs/reference/study.md": study_reference(),
        "docs/reference/cli.md": cli_reference(),
        "docs/tutorial.md": tutorial_page(),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    args = p.parse_args()
    stale = []
    for rel, text in generated().items():
        path = ROOT / rel
        if path.is_file() and path.read_text() == text:
            continue
        stale.append(rel)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    for rel in stale:
        print(("stale: " if args.check else "wrote ") + rel)
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
