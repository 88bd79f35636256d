#!/usr/bin/env python3
"""The library's module graph, from the code's own paths, checked against the README.

For every top-level module of src/ (src/X.rs or src/X/), collects the other
top-level modules it names (`use crate::Y...`, `crate::Y::...` in code,
`super::` from a module's root file), prints the graph bottom-up, and fails
(exit 1) when two modules depend on each other through any cycle, when a
module is missing from the README's code map, or when a module uses one that
the code map lists after it (the map is ordered bottom-up: each module may
use only those above it in the listing). main.rs is the binary and is left out.

Usage: python3 tools/module_deps.py [--dot]
"""
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, "src")


def top_modules():
    mods = {}
    for name in sorted(os.listdir(SRC)):
        path = os.path.join(SRC, name)
        if name in ("lib.rs", "main.rs"):
            continue
        if name.endswith(".rs"):
            mods[name[:-3]] = [path]
        elif os.path.isdir(path):
            files = []
            for d, _, fs in os.walk(path):
                files += [os.path.join(d, f) for f in fs if f.endswith(".rs")]
            mods[name] = sorted(files)
    return mods


def strip_comments(text):
    # Line comments (doc comments included) and block comments; string
    # literals are left alone (a path inside a string is rare and harmless).
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def uses(mod, files, names):
    deps = {}
    for f in files:
        text = strip_comments(open(f, encoding="utf-8").read())
        found = set(re.findall(r"\bcrate::([a-z_][a-z0-9_]*)", text))
        # `use crate::{a, b::c}` groups at the crate root.
        for group in re.findall(r"\bcrate::\{([^}]*)\}", text):
            found |= set(re.findall(r"(?:^|,)\s*([a-z_][a-z0-9_]*)", group))
        # super:: from a top-level module's root file reaches the crate root.
        rel = os.path.relpath(f, SRC)
        if rel == mod + ".rs" or rel == os.path.join(mod, "mod.rs"):
            found |= set(re.findall(r"\bsuper::([a-z_][a-z0-9_]*)", text))
        for y in found:
            if y in names and y != mod:
                deps.setdefault(y, os.path.relpath(f, ROOT))
    return deps


def code_map_order():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    m = re.search(r"## Code map\s*```(.*?)```", text, flags=re.S)
    if not m:
        sys.exit("README.md: no code map (a ``` block under '## Code map')")
    order = []
    for line in m.group(1).splitlines():
        for name in re.findall(r"^src/([a-z_][a-z0-9_]*)", line) + re.findall(
            r"^src/\{([^}]*)\}", line
        ):
            for n in re.split(r"[,\s]+", name):
                n = n.removesuffix(".rs")
                if n and n not in order:
                    order.append(n)
    return order


def cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main():
    mods = top_modules()
    graph = {m: uses(m, fs, mods) for m, fs in mods.items()}
    order = code_map_order()
    rank = {m: i for i, m in enumerate(order)}
    problems = []
    for comp in cycles({m: list(d) for m, d in graph.items()}):
        problems.append("import cycle: " + " <-> ".join(comp))
    for m in sorted(mods):
        if m not in rank:
            problems.append(f"src/{m} is not in the README's code map")
    for m, deps in sorted(graph.items()):
        for y, where in sorted(deps.items()):
            if m in rank and y in rank and rank[y] > rank[m]:
                problems.append(
                    f"upward import: {m} uses {y}, listed after it in the code map ({where})"
                )
    if "--dot" in sys.argv:
        print("digraph modules {")
        for m, deps in sorted(graph.items()):
            for y in sorted(deps):
                print(f"  {m} -> {y};")
        print("}")
    else:
        for m in sorted(graph, key=lambda m: rank.get(m, len(rank))):
            print(f"{m:10} -> {', '.join(sorted(graph[m], key=lambda y: rank.get(y, 99))) or '-'}")
    for p in problems:
        print("FAIL:", p, file=sys.stderr)
    if problems:
        sys.exit(1)
    print(f"ok: {len(graph)} modules, no cycle, no upward import", file=sys.stderr)


if __name__ == "__main__":
    main()
