"""The command-line reference (docs/reference/cli.md), generated from ``cli.build_parser``."""

import argparse
from typing import List

from drake_imp.apps.cli import build_parser
from drake_imp.sim.schema_doc import md_text


def _option(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    flags = ", ".join(f"`{o}`" for o in action.option_strings)
    if action.nargs == 0:
        return flags
    meta = action.metavar or (("{" + ",".join(map(str, action.choices)) + "}")
                              if action.choices else action.dest.upper())
    return f"{flags} `{meta}`"


def _help(action: argparse.Action) -> str:
    text = " ".join((action.help or "").split())
    extra = []
    if action.required and action.option_strings:
        extra.append("required")
    if isinstance(action, argparse._AppendAction) and "repeatable" not in text:
        extra.append("repeatable")
    return md_text(text + (f" ({', '.join(extra)})" if extra else ""))


def cli_reference() -> str:
    """The Markdown reference of every subcommand and option of ``drake-imp``."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    lines: List[str] = [
        "# Command-line reference", "",
        "Every subcommand and option of `drake-imp`, generated from its argument parser "
        "(`make reference` writes this page; `drake-imp COMMAND --help` prints the same).", "",
        f"{parser.description}", "", "| command | what it does |", "|---|---|"]
    lines += [f"| [`{name}`](#{name}) | {md_text(helps.get(name) or '')} |"
              for name in sub.choices]
    lines.append("")
    for name, p in sub.choices.items():
        lines += [f"## {name}", "", f"{md_text(helps.get(name) or '')}.", "", "```",
                  " ".join(p.format_usage().split()).replace("usage: ", ""), "```", ""]
        rows = [a for a in p._actions if not isinstance(a, argparse._HelpAction)]
        if rows:
            lines += ["| argument | description |", "|---|---|"]
            lines += [f"| {_option(a)} | {_help(a)} |" for a in rows]
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"
