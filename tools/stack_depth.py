#!/usr/bin/env python3
"""Worst-case stack depth of a call tree from GCC's -fcallgraph-info=su output (.ci files).

    python3 tools/stack_depth.py ROOT_SUBSTRING FILE.ci [FILE.ci ...]

Sums the static frame sizes along the deepest path from the function whose symbol contains
ROOT_SUBSTRING. Functions without a frame size in the files (library code such as memset or
libm) count as 0 and are listed, so the total is a lower bound for them. Fails (exit 1) on
recursion or dynamic frames, which have no static bound.
"""
from __future__ import annotations

import re
import sys
from functools import lru_cache

NODE = re.compile(r'node: \{ title: "([^"]+)" label: "((?:[^"\\]|\\.)*)"')
EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
SIZE = re.compile(r"(\d+) bytes \((static|dynamic[^)]*)\)")


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    root_pattern, files = argv[0], argv[1:]
    frames: dict[str, int] = {}
    kinds: dict[str, str] = {}
    calls: dict[str, set[str]] = {}
    for path in files:
        text = open(path, encoding="utf-8").read()
        for title, label in NODE.findall(text):
            size = SIZE.search(label)
            if size:
                frames[title] = int(size.group(1))
                kinds[title] = size.group(2)
        for source, target in EDGE.findall(text):
            calls.setdefault(source, set()).add(target)
    roots = [t for t in frames if root_pattern in t]
    if not roots:
        print(f"stack_depth: no function matching '{root_pattern}'", file=sys.stderr)
        return 1
    unknown: set[str] = set()
    dynamic = [t for t, k in kinds.items() if k != "static"]

    @lru_cache(maxsize=None)
    def depth(node: str, stack: tuple[str, ...] = ()) -> tuple[int, tuple[str, ...]]:
        if node in stack:
            raise RecursionError(node)
        if node not in frames:
            unknown.add(node)
        best: tuple[int, tuple[str, ...]] = (0, ())
        for callee in sorted(calls.get(node, ())):
            below = depth(callee, stack + (node,))
            best = max(best, below)
        return frames.get(node, 0) + best[0], (node,) + best[1]

    try:
        total, path = max(depth(r) for r in roots)
    except RecursionError as error:
        print(f"stack_depth: recursion through {error}: no static bound", file=sys.stderr)
        return 1
    print(f"worst-case stack from {path[0].split(':')[-1][:60]}: {total} bytes over {len(path)} frames")
    for node in path:
        print(f"  {frames.get(node, 0):6d}  {node.split(':')[-1][:100]}")
    if unknown:
        print("  not counted (no frame size, library code): " + ", ".join(sorted(u.split(':')[-1] for u in unknown)))
    if dynamic:
        print("  dynamic frames present: " + ", ".join(dynamic))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
