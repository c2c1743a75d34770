"""Write ``configs/default.yaml`` and ``configs/measure.yaml``: every key of ``pqrshear run``
and ``pqrshear measure`` with the default that command uses and its documentation.

    python scripts/default_config.py           # rewrite both files
    python scripts/default_config.py --check   # exit 1 if either is out of date
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap

import yaml

from pqrshear.config import DEFAULT_CAMPAIGN, MEASURE_PROFILE, Config, MeasureConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILES = {
    "default.yaml": (Config, DEFAULT_CAMPAIGN, "the built-in default campaign of "
                     "`pqrshear run` (no CONFIG)", "[default campaign]"),
    "measure.yaml": (MeasureConfig, MEASURE_PROFILE, "the defaults of `pqrshear measure`",
                     "[measure]"),
}


def _scalar(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("\n...")


def render(cls, profile, what, mark) -> str:
    lines = [f"# {what}, every key listed (written by scripts/default_config.py).",
             f"# Keys marked {mark} take that command's own default; the others the shared",
             "# schema's.  `pqrshear config --keys` prints the same table."]
    current: list[str] = []
    for key, default, doc in cls.describe():
        parts = key.split(".")
        depth = len(parts) - 1
        if depth == 0 or not current or current[0] != parts[0]:
            lines.append("")
        for i, part in enumerate(parts[:-1]):
            if len(current) <= i or current[i] != part:
                current = current[:i] + [part]
                lines.append("  " * i + f"{part}:")
        current = current[:depth]
        indent = "  " * depth
        note = f" {mark}" if _in(profile, key) else ""
        lines += [f"{indent}# {t}" for t in textwrap.wrap(doc + note, 88 - len(indent))]
        lines.append(f"{indent}{parts[-1]}: {_scalar(default)}")
    return "\n".join(lines) + "\n"


def _in(profile, key) -> bool:
    node = profile
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    stale = []
    for name, spec in FILES.items():
        path = os.path.join(ROOT, "configs", name)
        text = render(*spec)
        old = open(path, encoding="utf-8").read() if os.path.exists(path) else None
        if args.check:
            if old != text:
                stale.append(name)
        else:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
    if stale:
        print(f"configs/{', configs/'.join(stale)} out of date: run "
              "python scripts/default_config.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
