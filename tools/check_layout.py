"""Lists what the layout rules of DESIGN.md forbid: modules over 600 lines and
functions over 80 lines (unless a ``# long:`` comment on the ``def`` line or in
the comment block right above it says why).  Exit 1 if any.

    python tools/check_layout.py [--max-module 600] [--max-function 80]
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def long_functions(path: Path, limit: int) -> list[tuple[str, int, int]]:
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            first = node.decorator_list[0].lineno if node.decorator_list else node.lineno
            i = first - 2  # the comment block right above the def (or its decorators)
            while i >= 0 and lines[i].lstrip().startswith("#"):
                i -= 1
            around = " ".join(lines[i + 1:node.lineno])
            if n > limit and "# long:" not in around:
                out.append((node.name, node.lineno, n))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-module", type=int, default=600)
    ap.add_argument("--max-function", type=int, default=80)
    args = ap.parse_args(argv)
    bad = 0
    for p in sorted((ROOT / "uavmission").rglob("*.py")):
        rel = p.relative_to(ROOT)
        n = len(p.read_text(encoding="utf-8").splitlines())
        if n > args.max_module:
            print(f"{rel}: {n} lines > {args.max_module}")
            bad += 1
        for name, line, size in long_functions(p, args.max_function):
            print(f"{rel}:{line}: {name}() has {size} lines > {args.max_function}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
