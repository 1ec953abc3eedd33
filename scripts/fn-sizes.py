#!/usr/bin/env python3
"""Lines per Rust function, from its `fn` line to its closing brace.

Usage: scripts/fn-sizes.py [--over N] [PATH ...]   (default: src, over 0)
Prints `lines  file:line  name`, longest first. Braces inside string and
char literals and comments are skipped; good enough for rustfmt'd code.
"""
import re
import sys
from pathlib import Path

FN = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?((const|async|unsafe|extern \"C\")\s+)*fn\s+(\w+)")


def strip(line, state):
    """The line without literals and comments; `state` carries block comments."""
    out, i = [], 0
    while i < len(line):
        if state["block"]:
            j = line.find("*/", i)
            if j < 0:
                return "".join(out)
            state["block"], i = False, j + 2
            continue
        c = line[i]
        if line.startswith("//", i):
            break
        if line.startswith("/*", i):
            state["block"], i = True, i + 2
            continue
        if c == '"':
            j = i + 1
            while j < len(line) and line[j] != '"':
                j += 2 if line[j] == "\\" else 1
            i = j + 1
            continue
        if c == "'" and re.match(r"'(\\.|[^\\'])'", line[i:]):
            i += len(re.match(r"'(\\.|[^\\'])'", line[i:]).group(0))
            continue
        out.append(c)
        i += 1
    return "".join(out)


def functions(path):
    lines = path.read_text().splitlines()
    found, stack, state, depth = [], [], {"block": False}, 0
    for n, raw in enumerate(lines, 1):
        m = FN.match(raw)
        code = strip(raw, state)
        if m:
            stack.append((m.group(5), n, depth, False))
        for c in code:
            if c == "{":
                depth += 1
                if stack and not stack[-1][3] and depth == stack[-1][2] + 1:
                    name, start, d, _ = stack[-1]
                    stack[-1] = (name, start, d, True)
            elif c == "}":
                depth -= 1
                if stack and stack[-1][3] and depth == stack[-1][2]:
                    name, start, _, _ = stack.pop()
                    found.append((n - start + 1, f"{path}:{start}", name))
        if stack and not stack[-1][3] and code.rstrip().endswith(";"):
            stack.pop()  # a declaration without a body (trait method)
    return found


def main(argv):
    over, paths = 0, []
    it = iter(argv)
    for a in it:
        if a == "--over":
            over = int(next(it))
        else:
            paths.append(a)
    files = []
    for p in map(Path, paths or ["src"]):
        files += sorted(p.rglob("*.rs")) if p.is_dir() else [p]
    rows = sorted((f for path in files for f in functions(path)), reverse=True)
    for size, where, name in rows:
        if size > over:
            print(f"{size:5}  {where}  {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
