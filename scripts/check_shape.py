"""The shape check of issue #19: modules over ~500 lines, functions over ~80 lines, JS files over
~400 lines, and import circles among the project's own modules (pipeline, vehicle, server, cli).

    python scripts/check_shape.py            # prints what is over, exit 1 when anything is
    python scripts/check_shape.py --all      # also the ten longest modules and functions

Every import counts for a circle, a lazy one inside a function too (it runs later, but the two
modules still depend on each other); only `if TYPE_CHECKING:` imports, which never run, do not."""
from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "vehicle", "server", "cli")
MAX_MODULE, MAX_FUNCTION, MAX_JS = 500, 80, 400


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _resolve(name: str, level: int, here: str, is_pkg: bool) -> str:
    if level == 0:
        return name
    base = here.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([name] if name else []))


def top_level_imports(mod: str, path: Path, known: set[str]) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    deps: set[str] = set()

    def add(target: str) -> None:
        while target and target not in known:
            target = target.rpartition(".")[0]
        if target and target != mod:
            deps.add(target)

    def visit(body) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                for a in node.names:
                    add(a.name)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node.module or "", node.level, mod, is_pkg)
                for a in node.names:
                    full = f"{base}.{a.name}" if base else a.name
                    add(full if full in known else base)
            elif isinstance(node, ast.If):
                # `if TYPE_CHECKING:` imports never run
                test = node.test
                if not (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") and not (
                        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
                    visit(node.body)
                    visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)
                for h in node.handlers:
                    visit(h.body)
            elif isinstance(node, (ast.With, ast.For, ast.While)):
                visit(node.body)
    visit(tree.body)
    for node in ast.walk(tree):   # lazy imports inside functions and methods
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            visit(node.body)
    return deps


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each one circle."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    sys.setrecursionlimit(10_000)

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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
    for v in graph:
        if v not in index:
            strong(v)
    return out


def long_functions(path: Path) -> list[tuple[int, str, int]]:
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            out.append((n, node.name, node.lineno))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="also list the longest modules and functions")
    a = ap.parse_args()
    mods = modules()
    known = set(mods)
    bad = 0
    sizes = sorted(((len(p.read_text().splitlines()), m) for m, p in mods.items()), reverse=True)
    for n, m in sizes:
        if n > MAX_MODULE:
            print(f"module   {n:5d} lines  {mods[m].relative_to(ROOT)}")
            bad += 1
    funcs = []
    for m, p in mods.items():
        for n, name, line in long_functions(p):
            funcs.append((n, f"{p.relative_to(ROOT)}:{line} {name}"))
    funcs.sort(reverse=True)
    for n, where in funcs:
        if n > MAX_FUNCTION:
            print(f"function {n:5d} lines  {where}")
            bad += 1
    for p in sorted((ROOT / "static").rglob("*.js")):
        n = len(p.read_text().splitlines())
        if n > MAX_JS:
            print(f"js       {n:5d} lines  {p.relative_to(ROOT)}")
            bad += 1
    graph = {m: top_level_imports(m, p, known) for m, p in mods.items()}
    for c in cycles(graph):
        print("circle   " + " <-> ".join(c))
        bad += 1
    if a.all:
        print("longest modules:", ", ".join(f"{m} {n}" for n, m in sizes[:10]))
        print("longest functions:", ", ".join(f"{w} {n}" for n, w in funcs[:10]))
    print(f"{bad} over (module > {MAX_MODULE}, function > {MAX_FUNCTION}, js > {MAX_JS} lines, import circles)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
