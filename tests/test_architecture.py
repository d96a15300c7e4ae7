"""The layout explains the system: every module is in docs/ARCHITECTURE.md, and the layers
only import downwards (core -> supervisor / learners -> algorithms -> runs -> analysis ->
front ends)."""

import ast
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# layer of each module prefix (longest prefix wins)
LAYERS = {
    "fitjax": 0,
    "fitjax.cpu": 0,
    "fitjax.protocols": 0,
    "fitjax.envs": 1,
    "fitjax.core": 1,
    "fitjax.supervisor": 2,
    "fitjax.learners": 2,
    "fitjax.algorithms": 3,
    "fitjax.runs": 4,
    "fitjax.analysis": 5,
    "fitjax.cli": 6,
    "fitjax.study": 6,
    "fitjax.export": 6,
}


def package_modules() -> dict[str, str]:
    """Dotted module name -> file, for src/fitjax and the top-level envs/ (shipped as fitjax.envs)."""
    out = {}
    for base, prefix in ((os.path.join(ROOT, "src", "fitjax"), "fitjax"), (os.path.join(ROOT, "envs"), "fitjax.envs")):
        for folder, dirs, files in os.walk(base):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            rel = os.path.relpath(folder, base)
            parts = [prefix] + ([] if rel == "." else rel.split(os.sep))
            for name in files:
                if name.endswith(".py"):
                    mod = ".".join(parts + ([] if name == "__init__.py" else [name[:-3]]))
                    out[mod] = os.path.join(folder, name)
    return out


def layer(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def imported_fitjax_modules(path: str, module: str) -> set[str]:
    tree = ast.parse(open(path).read())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("fitjax")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative (envs): resolve against the package
                package = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
                for _ in range(node.level - 1):
                    package = package.rsplit(".", 1)[0]
                name = package + ("." + node.module if node.module else "")
            else:
                name = node.module or ""
            if name.startswith("fitjax"):
                found.add(name)
                found |= {f"{name}.{a.name}" for a in node.names}
    modules = package_modules()
    return {m for m in found if m in modules}


def test_every_module_is_in_the_architecture_doc():
    doc = open(os.path.join(ROOT, "docs", "ARCHITECTURE.md")).read()
    named = set(re.findall(r"`(fitjax(?:\.\w+)*)`", doc))
    missing = sorted(set(package_modules()) - named)
    assert not missing, f"docs/ARCHITECTURE.md does not describe: {missing}"
    modules = set(package_modules())
    # a name is a module or an attribute of a module below the root
    stale = sorted(
        m for m in named if m not in modules and not any(m.startswith(p + ".") for p in modules - {"fitjax"})
    )
    assert not stale, f"docs/ARCHITECTURE.md names modules that do not exist: {stale}"


def test_layers_only_import_downwards():
    wrong = []
    for module, path in package_modules().items():
        for target in imported_fitjax_modules(path, module):
            if target != "fitjax" and layer(target) > layer(module):
                wrong.append(f"{module} (layer {layer(module)}) imports {target} (layer {layer(target)})")
    assert not wrong, "\n".join(wrong)


def test_the_import_scan_sees_imports():
    modules = package_modules()
    assert "fitjax.runs.driver" in imported_fitjax_modules(modules["fitjax.cli"], "fitjax.cli")
    assert "fitjax.envs.base" in imported_fitjax_modules(modules["fitjax.envs"], "fitjax.envs")
    assert layer("fitjax.runs.restore") == 4 and layer("fitjax.cpu") == 0
