"""The package's structure as a contract: one direction of imports, no cycles, no hidden imports, no outside references.

The layers, lowest first (README, "Layout"); a module may import modules of its
own layer or of a lower one, never of a higher one.  Imports inside functions
count as much as those at the top, so a cycle cannot hide in a function body;
each such import must say on its line, or the line above, why it is deferred.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "sgcmg"
REPO = PACKAGE.parents[1]

#: Layers from the bottom up: (name, the top-level modules or subpackages of sgcmg in it).
LAYERS = [
    ("utilities", {"_checks", "_jit", "_version", "output"}),
    ("models", {"models"}),
    ("params", {"params"}),
    ("control", {"control"}),
    ("sim", {"sim"}),
    ("analysis", {"analysis"}),
    ("studies", {"studies"}),
    ("report", {"report"}),
    ("application", {"api", "app", "bench", "fmu", "calibrate", "basilisk"}),
    ("interface", {"cli", "__main__", "__init__"}),
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else "__init__"
    for i, (_, members) in enumerate(LAYERS):
        if top in members:
            return i
    raise AssertionError(f"module {module} is in no layer of tests/test_architecture.py")


def _imports(module: str):
    """(target module, line number, inside a function?) of every sgcmg import of ``module``."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    in_function = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function.update(id(n) for n in ast.walk(node) if n is not node)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            names = [f"{stem}.{a.name}" for a in node.names] + [stem]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if not (name == "sgcmg" or name.startswith("sgcmg.")):
                continue
            while name not in MODULES and "." in name:
                name = name.rsplit(".", 1)[0]
            if name in MODULES and name != module:
                yield name, node.lineno, id(node) in in_function
                break


def test_every_module_is_in_a_layer():
    for module in MODULES:
        _layer(module)


def test_imports_point_down_the_layers():
    upward = []
    for module in MODULES:
        for target, line, _ in _imports(module):
            if _layer(target) > _layer(module):
                upward.append(f"{module}:{line} imports {target} ({LAYERS[_layer(module)][0]} -> "
                              f"{LAYERS[_layer(target)][0]})")
    assert not upward, "imports against the layers:\n" + "\n".join(upward)


def test_no_import_cycle_between_modules():
    graph = {m: {t for t, _, _ in _imports(m)} for m in MODULES}
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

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
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def _function_imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    yield node.lineno


def test_imports_inside_functions_say_why():
    silent = []
    for module, path in MODULES.items():
        lines = path.read_text(encoding="utf-8").splitlines()
        for n in _function_imports(path):
            here, above = lines[n - 1], lines[n - 2] if n >= 2 else ""
            block = [lines[i] for i in range(max(0, n - 4), n)]
            if "#" in here or any(x.strip().startswith("#") for x in block) or "#" in above:
                continue
            silent.append(f"{module}:{n}: {here.strip()}")
    assert not silent, "imports inside functions without a reason:\n" + "\n".join(silent)


def _private_names_imported(source: str, package: str) -> list[tuple[int, str]]:
    """(line, name) of every private name (one leading underscore) that ``source``, a module of ``package``,
    imports from another sgcmg module; importing a private module itself (``from ... import _jit``) is not one."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            stem = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                            + ([node.module] if node.module else []))
        else:
            stem = node.module or ""
        if not (stem == "sgcmg" or stem.startswith("sgcmg.")):
            continue
        out += [(node.lineno, a.name) for a in node.names if a.name.startswith("_") and not a.name.startswith("__")
                and f"{stem}.{a.name}" not in MODULES]
    return out


def test_no_module_imports_another_modules_private_names():
    """What one module uses of another is that module's public API: a private name stays in its module."""
    found = []
    for module, path in MODULES.items():
        package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
        found += [f"{module}:{line} imports {name}"
                  for line, name in _private_names_imported(path.read_text(encoding="utf-8"), package)]
    assert not found, "private names imported across modules:\n" + "\n".join(found)


def test_the_private_import_walk_sees_what_it_checks():
    # An anti-test: a relative and an absolute import of a private name are flagged; a private module, a
    # public name, a dunder and an outside package are not.
    source = ("from .fit import _reason, consider\nfrom sgcmg.params import _private\nfrom ... import _jit\n"
              "from .x import __version__\nfrom numpy import _core\n")
    assert _private_names_imported(source, "sgcmg.studies.identify") == [(1, "_reason"), (2, "_private")]


@pytest.mark.parametrize("folder", ["src", "docs", "README.md", "examples", "benchmarks"])
def test_no_reference_points_outside_the_repository(folder):
    """Every document the package or its docs cite lives in the repository (no paths to the project's
    working notes, no machine-specific paths)."""
    outside = re.compile(r"shared/(reference|spec|design|seed)|\.\./shared|/work/|/tmp/")
    root = REPO / folder
    files = [root] if root.is_file() else [p for p in root.rglob("*") if p.suffix in (".py", ".md", ".toml", ".html")]
    found = [f"{path.relative_to(REPO)}:{i}: {line.strip()[:100]}"
             for path in files for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
             if outside.search(line)]
    assert not found, "references outside the repository:\n" + "\n".join(found)


def test_tests_state_their_reasons_not_documents_outside_the_repository():
    """A test's comments give the physical or contract reason for what it asserts; the project's working
    notes are not part of the repository, so a test cannot point at them."""
    outside = re.compile(r"the brief|the issue\b|issue #|DEVELOPERS|shared/", re.IGNORECASE)
    found = [f"{path.relative_to(REPO)}:{i}: {line.strip()[:100]}"
             for path in sorted((REPO / "tests").rglob("*.py")) if path.name != "test_architecture.py"
             for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1) if outside.search(line)]
    assert not found, "tests citing documents outside the repository:\n" + "\n".join(found)


def test_parameter_references_resolve_to_sections_of_docs_parameters():
    """Every ``docs/parameters.md §X`` cited in the package names a section that exists there."""
    doc = (REPO / "docs" / "parameters.md").read_text(encoding="utf-8")
    anchors = set(re.findall(r"^#+ .*?§\s*(\w+)", doc, flags=re.M))
    cited = set()
    for path in PACKAGE.rglob("*.py"):
        cited.update(re.findall(r"docs/parameters\.md §(\w+)", path.read_text(encoding="utf-8")))
    assert cited, "the package cites no section (the pattern is wrong)"
    missing = sorted(cited - anchors)
    assert not missing, f"sections cited but not in docs/parameters.md: {missing}"
