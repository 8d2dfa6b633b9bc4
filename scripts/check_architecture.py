#!/usr/bin/env python3
"""Checks the shape ARCHITECTURE.md promises (issue 11); `tests/test_architecture.py` runs it.

- No import circles: the files of the Rust crates (a `use` or a path through `crate::`, `super::`,
  `self::`, a child module or another workspace crate counts; a child module's `super::` use
  counts) and of the Python package form no cycle, within or across crates.
- No catch-all: no crate holds more than 35 % of the Rust source lines (`crates/*/src`), and no
  source file (Rust or Python, tests excluded) is over 500 lines.
- True dependency lines: every workspace crate a crate's Cargo.toml names, and every other
  dependency it names, appears in that crate's row of ARCHITECTURE.md's dependency table.

Usage: scripts/check_architecture.py [--json]   (exit 1 and one line per finding on failure)
"""

from __future__ import annotations

import json
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_FILE_LINES = 500
MAX_CRATE_SHARE = 0.35

IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


def strip_rust(text: str) -> str:
    """The code without comments, string and char literals (so paths in them do not count)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 2
        elif c == "r" and re.match(r'r#*"', text[i:]):
            hashes = re.match(r"r(#*)\"", text[i:]).group(1)
            end = text.find('"' + hashes, i + 2 + len(hashes))
            i = n if end < 0 else end + 1 + len(hashes)
            out.append('""')
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            i = j + 1
            out.append('""')
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i:]):
            i += len(re.match(r"'(\\.|[^\\'])'", text[i:]).group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def expand_use(tree: str) -> list[list[str]]:
    """`a::{b::{c, d as e}, self}` → [[a, b, c], [a, b, d], [a]]."""
    tree = tree.strip()
    depth, brace = 0, -1
    for k, ch in enumerate(tree):
        if ch == "{" and depth == 0:
            brace = k
            break
    if brace < 0:
        head = re.sub(r"\s+as\s+\w+$", "", tree)
        return [[s for s in head.split("::") if s and s != "*"]]
    prefix = [s for s in tree[:brace].split("::") if s]
    inner = tree[brace + 1 : tree.rindex("}")]
    parts, depth, start = [], 0, 0
    for k, ch in enumerate(inner):
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(inner[start:k])
            start = k + 1
    parts.append(inner[start:])
    paths = []
    for part in (p.strip() for p in parts):
        if not part:
            continue
        for sub in expand_use(part):
            paths.append(prefix + [s for s in sub if s != "self"])
    return paths


class RustModule:
    def __init__(self, crate: str, path: tuple[str, ...], file: Path):
        self.crate, self.path, self.file = crate, path, file

    @property
    def dir(self) -> Path:
        if self.file.name in ("lib.rs", "main.rs", "mod.rs"):
            return self.file.parent
        return self.file.with_suffix("")

    def child_file(self, name: str) -> Path | None:
        for f in (self.dir / f"{name}.rs", self.dir / name / "mod.rs"):
            if f.is_file():
                return f
        return None


def rust_modules() -> tuple[dict[Path, RustModule], dict[str, RustModule]]:
    """Every module file of the workspace crates, and each crate's root (by its Rust name)."""
    modules: dict[Path, RustModule] = {}
    roots: dict[str, RustModule] = {}
    for manifest in sorted(ROOT.glob("crates/*/Cargo.toml")):
        spec = tomllib.loads(manifest.read_text())
        name = spec.get("lib", {}).get("name") or spec["package"]["name"].replace("-", "_")
        src = manifest.parent / "src"
        for root_name in ("lib.rs", "main.rs"):
            root_file = src / root_name
            if not root_file.is_file():
                continue
            crate = name if root_name == "lib.rs" else f"{name}(bin)"
            stack = [RustModule(crate, (), root_file)]
            if root_name == "lib.rs":
                roots[name] = stack[0]
            while stack:
                m = stack.pop()
                modules[m.file] = m
                for child in re.findall(rf"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+({IDENT})\s*;", strip_rust(m.file.read_text()), re.M):
                    f = m.child_file(child)
                    if f is not None:
                        stack.append(RustModule(crate, m.path + (child,), f))
    return modules, roots


def split_inline_modules(code: str) -> tuple[str, list[str]]:
    """The code outside inline `mod name { … }` blocks, and each block's body."""
    outer, blocks, pos = [], [], 0
    for m in re.finditer(rf"\bmod\s+{IDENT}\s*\{{", code):
        if m.start() < pos:
            continue
        depth, k = 1, m.end()
        while k < len(code) and depth:
            depth += {"{": 1, "}": -1}.get(code[k], 0)
            k += 1
        outer.append(code[pos : m.start()])
        blocks.append(code[m.end() : k - 1])
        pos = k
    outer.append(code[pos:])
    return "".join(outer), blocks


def rust_edges() -> dict[Path, set[Path]]:
    """File → the files it uses. A path is followed to the file that defines the item: through
    child modules and through `pub use` re-exports (a crate's facade re-exporting its modules is
    an edge from the facade, not from its users)."""
    modules, roots = rust_modules()
    by_path = {(m.crate, m.path): m for m in modules.values()}
    codes = {f: strip_rust(f.read_text()) for f in modules}
    # Per module: the names its `pub use` / `pub(crate) use` re-export, and the path each stands for.
    reexports: dict[Path, dict[str, list[str]]] = {}
    for f, code in codes.items():
        table = {}
        for tree in re.findall(r"\bpub(?:\([^)]*\))?\s+use\s+([^;]+);", code):
            for path in expand_use(tree.replace("\n", " ")):
                alias = re.search(rf"\bas\s+({IDENT})\s*$", tree) if "{" not in tree else None
                if path:
                    table[alias.group(1) if alias else path[-1]] = path
        reexports[f] = table

    def resolve(m: RustModule, p: list[str], depth: int = 0) -> RustModule | None:
        """The module file `p`, used in module `m`, ends up in (None: outside the workspace)."""
        p = [s.strip() for s in p if s.strip()]
        if not p or depth > 8:
            return None
        if p[0] == "crate":
            base, rest = by_path[(m.crate, ())], p[1:]
        elif p[0] in ("super", "self"):
            base, k = m, 0
            while k < len(p) and p[k] in ("super", "self"):
                if p[k] == "super":
                    base = by_path.get((m.crate, base.path[:-1]), base)
                k += 1
            rest = p[k:]
        elif p[0] in roots:
            base, rest = roots[p[0]], p[1:]
        elif (m.crate, m.path + (p[0],)) in by_path:
            base, rest = m, p
        else:
            return None
        cur = base
        for k, seg in enumerate(rest):
            nxt = by_path.get((cur.crate, cur.path + (seg,)))
            if nxt is not None:
                cur = nxt
                continue
            target = reexports[cur.file].get(seg)
            if target is not None:
                return resolve(cur, target + rest[k + 1 :], depth + 1) or cur
            break
        return cur

    children: dict[Path, list[str]] = {}
    for crate, path in by_path:
        if path:
            children.setdefault(by_path[(crate, path[:-1])].file, []).append(path[-1])
    edges: dict[Path, set[Path]] = {f: set() for f in modules}
    for m in modules.values():
        outer, inline = split_inline_modules(codes[m.file])
        paths = []
        for code, nested in ((outer, False), *((c, True) for c in inline)):
            found = [p for t in re.findall(r"\buse\s+([^;]+);", code) for p in expand_use(t.replace("\n", " "))]
            heads = "|".join(["crate", "super", "self", r"ec_\w+", *children.get(m.file, [])])
            found += [p.split("::") for p in re.findall(rf"(?<![\w:.])(?:{heads})(?:::{IDENT})+", code)]
            # Inside an inline `mod tests { … }`, `super` is the file's own module.
            paths += [["self", *p[1:]] if nested and p and p[0] == "super" else p for p in found]
        for p in paths:
            target = resolve(m, p)
            if target is not None and target.file != m.file:
                edges[m.file].add(target.file)
    return edges


def python_edges() -> dict[Path, set[Path]]:
    pkg = ROOT / "py" / "perception"
    files = {f: ".".join(f.relative_to(pkg).with_suffix("").parts) for f in pkg.rglob("*.py")}
    by_name = {name.removesuffix(".__init__"): f for f, name in files.items()}
    edges: dict[Path, set[Path]] = {f: set() for f in files}
    for f, name in files.items():
        package = name.rsplit(".", 1)[0] if not f.name == "__init__.py" else name.removesuffix(".__init__")
        for line in f.read_text().splitlines():
            m = re.match(r"\s*from\s+(\.*)([\w.]*)\s+import\s+(.+)", line)
            targets = []
            if m:
                dots, mod, names = m.groups()
                if dots:
                    base = package.split(".")
                    base = base[: len(base) - (len(dots) - 1)]
                    mod = ".".join(base + ([mod] if mod else []))
                for n in re.split(r"[,\s()]+", names):
                    if n and n != "as":
                        targets.append(f"{mod}.{n}")
                targets.append(mod)
            else:
                m = re.match(r"\s*import\s+([\w.]+)", line)
                if m:
                    targets.append(m.group(1))
            for t in targets:
                while t and t not in by_name:
                    t = t.rsplit(".", 1)[0] if "." in t else ""
                # Importing a package's __init__ from inside it (for a sibling) is not an edge.
                if t and by_name[t] != f and not (by_name[t].name == "__init__.py" and name.startswith(t + ".")):
                    edges[f].add(by_name[t])
    return edges


def cycles(edges: dict[Path, set[Path]]) -> list[list[Path]]:
    """Strongly connected components with more than one file (Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    sys.setrecursionlimit(10000)
    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def source_files() -> list[Path]:
    rust = [f for f in ROOT.glob("crates/*/src/**/*.rs")]
    python = [f for f in (ROOT / "py").rglob("*.py") if "tests" not in f.parts]
    return sorted(rust + python)


def crate_lines() -> dict[str, int]:
    return {d.name: sum(len(f.read_text().splitlines()) for f in (d / "src").rglob("*.rs")) for d in sorted(ROOT.glob("crates/*")) if (d / "src").is_dir()}


def documented_dependencies() -> dict[str, set[str]]:
    """ARCHITECTURE.md's dependency table: `| crate | depends on | … |`, names in backticks."""
    text = (ROOT / "ARCHITECTURE.md").read_text()
    section = text.split("## Dependencies", 1)[1] if "## Dependencies" in text else ""
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0].startswith("`"):
            table[cells[0].strip("`")] = set(re.findall(r"`([\w-]+)`", cells[1]))
    return table


def cargo_dependencies() -> dict[str, set[str]]:
    deps = {}
    for manifest in sorted(ROOT.glob("crates/*/Cargo.toml")):
        spec = tomllib.loads(manifest.read_text())
        deps[spec["package"]["name"]] = set(spec.get("dependencies", {}))
    return deps


def findings() -> list[str]:
    out = []
    for comp in cycles(rust_edges()) + cycles(python_edges()):
        out.append("import circle: " + " ↔ ".join(str(f.relative_to(ROOT)) for f in comp))
    for f in source_files():
        n = len(f.read_text().splitlines())
        if n > MAX_FILE_LINES:
            out.append(f"{f.relative_to(ROOT)}: {n} lines (at most {MAX_FILE_LINES})")
    lines = crate_lines()
    total = sum(lines.values())
    for crate, n in lines.items():
        if n > MAX_CRATE_SHARE * total:
            out.append(f"crates/{crate}: {n} of {total} Rust source lines ({100 * n / total:.0f} %, at most {100 * MAX_CRATE_SHARE:.0f} %)")
    documented = documented_dependencies()
    for crate, deps in cargo_dependencies().items():
        if crate not in documented:
            out.append(f"ARCHITECTURE.md: no row for {crate} in the dependency table")
            continue
        for dep in sorted(deps - documented[crate]):
            out.append(f"crates/{crate}/Cargo.toml depends on {dep}, which ARCHITECTURE.md's dependency table does not list")
        for dep in sorted(documented[crate] - deps):
            out.append(f"ARCHITECTURE.md lists {dep} for {crate}, which its Cargo.toml does not depend on")
    return out


def main() -> int:
    found = findings()
    if "--json" in sys.argv:
        lines = crate_lines()
        print(json.dumps({"findings": found, "crate_lines": lines, "total_lines": sum(lines.values())}, indent=2))
    else:
        for line in found:
            print(line)
        if not found:
            lines = crate_lines()
            total = sum(lines.values())
            shares = ", ".join(f"{c} {100 * n / total:.0f} %" for c, n in lines.items())
            print(f"architecture ok: no import circles, no file over {MAX_FILE_LINES} lines, Rust lines per crate: {shares}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
