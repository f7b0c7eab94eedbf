"""The architecture of docs/architecture.md, held to the code.

The code map's "may use" column is the whole list of metarl crates a crate may depend on; these
tests read it and compare it with every crate's Cargo.toml, check that no two modules of a
crate depend on each other in a circle (`crate::` and `super::` paths outside comments and test
modules), and keep the number of functions longer than 80 lines from growing (a ratchet: lower
`LONG_FUNCTIONS_AT_MOST` when one is split, never raise it).
"""

from __future__ import annotations

import pathlib
import re
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[2]
CRATES = ROOT / "crates"


def allowed_dependencies() -> dict[str, set[str]]:
    """The code map of docs/architecture.md: crate -> the metarl crates it may use."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| `(metarl-[a-z]+)` \|.*\| ([^|]+) \|$", text, flags=re.M)
    assert rows, "no code map table in docs/architecture.md"
    table = {}
    for crate, may_use in rows:
        names = [n.strip() for n in may_use.split(",")]
        table[crate] = {f"metarl-{n}" for n in names if n and n != "-"}
    return table


def declared_dependencies(manifest: pathlib.Path) -> set[str]:
    """The metarl crates a Cargo.toml's [dependencies] (any target) name."""
    data = tomllib.loads(manifest.read_text(encoding="utf-8"))
    sections = [data.get("dependencies", {}), data.get("build-dependencies", {})]
    sections += [t.get("dependencies", {}) for t in data.get("target", {}).values()]
    return {name for sec in sections for name in sec if name.startswith("metarl-")}


def test_every_crate_is_on_the_map_and_uses_only_what_it_may():
    table = allowed_dependencies()
    crates = sorted(p.name for p in CRATES.iterdir() if (p / "Cargo.toml").exists())
    assert set(crates) == set(table), f"crates {crates} vs code map {sorted(table)}"
    for crate in crates:
        used = declared_dependencies(CRATES / crate / "Cargo.toml")
        extra = used - table[crate]
        assert not extra, f"{crate} depends on {sorted(extra)}, beyond the code map's {sorted(table[crate])}"


def module_graph(src: pathlib.Path) -> dict[str, set[str]]:
    """Module path -> the modules of the same crate it refers to."""
    files = sorted(src.rglob("*.rs"))

    def name(path: pathlib.Path) -> str:
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] in ("mod", "lib", "main"):
            parts = parts[:-1]
        return "::".join(parts)

    mods = {name(f): f for f in files}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        code = path.read_text(encoding="utf-8").split("#[cfg(test)]")[0]
        code = "\n".join(line for line in code.splitlines() if not line.strip().startswith("//"))
        for ref in re.findall(r"crate::([a-z_][a-z0-9_]*(?:::[a-z_][a-z0-9_]*)*)", code):
            parts = ref.split("::")
            for k in range(len(parts), 0, -1):
                target = "::".join(parts[:k])
                if target in mods:
                    # A module may use its own children and its ancestors' items freely.
                    if target != mod and not mod.startswith(target + "::"):
                        graph[mod].add(target)
                    break
        parent = "::".join(mod.split("::")[:-1])
        for child in re.findall(r"\bsuper::([a-z_][a-z0-9_]*)", code):
            target = f"{parent}::{child}" if parent else child
            if mod and target in mods and target != mod:
                graph[mod].add(target)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    sys.setrecursionlimit(10_000)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_module_depends_on_itself_through_others():
    for crate in sorted(CRATES.iterdir()):
        src = crate / "src"
        if src.is_dir():
            found = circles(module_graph(src))
            assert not found, f"{crate.name}: modules in a circle: {found}"


#: Functions outside tests longer than this many lines count as long (docs/architecture.md,
#: "Invariants": there are none).
LONG_FUNCTION = 80
#: How many long functions there may be: none since issue 18 split the last of them.
LONG_FUNCTIONS_AT_MOST = 0


def long_functions(path: pathlib.Path) -> list[tuple[int, str]]:
    """(length, name) of every function longer than LONG_FUNCTION lines outside the file's
    test module, by brace counting (strings and comments stripped)."""
    lines = path.read_text(encoding="utf-8").split("\n")
    end = next((i for i, line in enumerate(lines) if line.startswith("#[cfg(test)]")), len(lines))
    found = []
    i = 0
    fn_start = re.compile(r"\s*(pub(\([a-z]+\))?\s+)?(const\s+)?(async\s+)?fn\s+([a-z_0-9]+)")
    while i < end:
        m = fn_start.match(lines[i])
        if not m or lines[i].strip().startswith("//"):
            i += 1
            continue
        depth, started, j = 0, False, i
        while j < end:
            code = re.sub(r'"(\\.|[^"\\])*"', '""', lines[j])
            code = re.sub(r"'(\\.|[^'\\])'", "''", code).split("//")[0]
            depth += code.count("{") - code.count("}")
            started = started or "{" in code
            if (started and depth <= 0) or (not started and code.rstrip().endswith(";")):
                break
            j += 1
        if j - i + 1 > LONG_FUNCTION:
            found.append((j - i + 1, m.group(5)))
        i = j + 1 if started else i + 1
    return found


def test_long_functions_do_not_multiply():
    long = []
    for path in sorted(CRATES.glob("*/src/**/*.rs")):
        long += [(n, f"{path.relative_to(CRATES)}:{name}") for n, name in long_functions(path)]
    long.sort(reverse=True)
    listing = "\n".join(f"{n:4} {where}" for n, where in long)
    assert len(long) <= LONG_FUNCTIONS_AT_MOST, (
        f"{len(long)} functions over {LONG_FUNCTION} lines (at most {LONG_FUNCTIONS_AT_MOST}):\n{listing}"
    )


def test_the_circle_finder_finds_circles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(graph) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []
