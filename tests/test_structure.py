"""Source rules of the package and the agents: no module reads another's underscore
attributes, no import circle, and the numba cache's dependency graph read from the imports."""

from __future__ import annotations

import ast
from pathlib import Path

from fourws_gym.compiled import cache as _cache

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("fourws_gym", "agents", "experiments")


def _private_reads(path: Path) -> list[str]:
    """Underscore attributes that ``path`` reads on anything but ``self`` / ``cls`` or a
    name imported from outside the project, and underscore names it imports from another
    project module (underscore modules excepted)."""
    tree = ast.parse(path.read_text())
    foreign = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import | ast.ImportFrom):
            mod = n.module or "" if isinstance(n, ast.ImportFrom) else ""
            project = isinstance(n, ast.ImportFrom) and (n.level > 0 or mod.split(".")[0] in
                                                         ("fourws_gym", "agents", "experiments"))
            for a in n.names:
                top = a.name.split(".")[0]
                if not project and top not in ("fourws_gym", "agents", "experiments"):
                    foreign.add(a.asname or top)
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__"):
            base = n.value
            while isinstance(base, ast.Attribute | ast.Call | ast.Subscript):
                base = base.func if isinstance(base, ast.Call) else base.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls", *foreign):
                continue
            out.append(f"{path.relative_to(ROOT)}:{n.lineno}: .{n.attr}")
        if isinstance(n, ast.ImportFrom):
            for a in n.names:
                private = a.name.startswith("_") and not a.name.startswith("__")
                if private and not _is_module(path, n, a.name):
                    out.append(f"{path.relative_to(ROOT)}:{n.lineno}: import {a.name}")
    return out


def _is_module(path: Path, node: ast.ImportFrom, name: str) -> bool:
    base = path.parent
    for _ in range(node.level - 1):
        base = base.parent
    if node.level == 0:
        base = ROOT
    for part in (node.module or "").split("."):
        base = base / part if part else base
    return (base / f"{name}.py").exists() or (base / name).is_dir()


#: Other libraries' underscore attributes that have no public form: numba's dispatcher's
#: cache (where its index is, and the in-memory fallback), stable-baselines3's update count
#: (set on a converted model) and its callback's step hook (``super()._on_step()``),
#: RLlib's local learner; and the CLI's own argparse namespace's command.
_ALLOWED = {"fourws_gym/compiled/cache.py": {"._cache"},
            "experiments/backend_sbx.py": {"._n_updates"},
            "experiments/train.py": {"._on_step"},
            "experiments/train_rllib.py": {"._learner"},
            "experiments/cli.py": {"._run"}}  # fmt: skip


def test_no_module_reads_another_modules_underscore_attributes():
    files = [f for d in PROJECT for f in sorted((ROOT / d).rglob("*.py"))
             if "__pycache__" not in f.parts]  # fmt: skip
    found = []
    for f in files:
        rel = str(f.relative_to(ROOT))
        found += [r for r in _private_reads(f)
                  if r.split(": ", 1)[1] not in _ALLOWED.get(rel, ())]  # fmt: skip
    assert found == []


def _module(f: Path) -> str:
    return ".".join(f.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def _import_graph() -> dict[str, set[str]]:
    """Project module -> the project modules it imports (anywhere in it; ``from pkg import
    name`` counts the submodule ``pkg.name`` where there is one, else ``pkg``)."""
    files = [f for d in PROJECT for f in (ROOT / d).rglob("*.py") if "__pycache__" not in f.parts]
    mods = {_module(f): f for f in files}
    graph = {}
    for name, f in mods.items():
        pkg = name if f.name == "__init__.py" else name.rpartition(".")[0]
        out = set()
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.ImportFrom):
                if n.level:
                    parts = pkg.split(".")
                    base = ".".join(parts[: len(parts) - (n.level - 1)])
                    mod = f"{base}.{n.module}" if n.module else base
                else:
                    mod = n.module or ""
                for a in n.names:
                    sub = f"{mod}.{a.name}"
                    out.add(sub if sub in mods else mod)
            elif isinstance(n, ast.Import):
                out |= {a.name for a in n.names}
        graph[name] = {m for m in out if m in mods and m != name}
    return graph


def test_no_import_circle_among_the_project_modules():
    graph = _import_graph()
    assert "fourws_gym.envs.task" not in graph["fourws_gym.compiled.aot"]
    assert "fourws_gym.envs.layout" in graph["fourws_gym.compiled.aot"]  # (numba-free)

    def cycle_from(node, stack, seen):
        for nxt in graph[node]:
            if nxt in stack:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in seen:
                seen.add(nxt)
                found = cycle_from(nxt, [*stack, nxt], seen)
                if found:
                    return found
        return None

    for name in graph:
        assert cycle_from(name, [name], set()) is None


def test_the_stepper_alone_chooses_the_compiled_entries():
    """Which machine code runs is chosen in ``fourws_gym/compiled/`` alone: no other module
    (but the task and the kernel, which define the entries) picks an entry's Magic Formula
    form, asks for the ahead-of-time build's function, names the task's compiled entries or
    sets numba's thread count."""
    entries = {"magic_formula_only", "env_step_info", "env_step_info_mf", "env_step_batch",
               "env_step_batch_mf", "env_step_blocks", "env_step_blocks_threads", "env_run",
               "env_run_mf", "integrate", "build_path"}  # fmt: skip
    owners = ("fourws_gym/compiled/", "fourws_gym/envs/task.py", "fourws_gym/kernel.py",
              "fourws_gym/envs/path.py")  # fmt: skip
    found = []
    for d in PROJECT:
        for f in sorted((ROOT / d).rglob("*.py")):
            rel = f.relative_to(ROOT).as_posix()
            if "__pycache__" in f.parts or rel.startswith(owners):
                continue
            for n in ast.walk(ast.parse(f.read_text())):
                name = n.attr if isinstance(n, ast.Attribute) else getattr(n, "id", None)
                base = getattr(getattr(n, "value", None), "id", None)
                if isinstance(n, ast.alias):
                    name = n.name
                if (name in entries and base != "stepper") or (
                        name == "entry" and base == "aot") or (
                        name == "set_num_threads" and base in ("numba", "nb")):  # fmt: skip
                    found.append(f"{rel}:{n.lineno if hasattr(n, 'lineno') else ''}: {name}")
    assert found == []


def test_the_layout_module_needs_no_numba():
    graph = _import_graph()
    tree = ast.parse((ROOT / "fourws_gym" / "envs" / "layout.py").read_text())
    top = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
           for a in n.names} | {(n.module or "").split(".")[0] for n in ast.walk(tree)
                                if isinstance(n, ast.ImportFrom) and not n.level}  # fmt: skip
    assert "numba" not in top
    assert graph["fourws_gym.envs.layout"] == {"fourws_gym.fields"}


def test_the_cache_dependencies_are_read_from_the_imports():
    deps = _cache.depends()
    assert set(deps) == {"fastmath.py", "tires.py", "kernel.py", "envs/path.py", "envs/task.py"}
    assert deps["fastmath.py"] == ()
    assert {"fastmath.py", "tires.py", "fields.py"} <= set(deps["kernel.py"])
    task = set(deps["envs/task.py"])
    assert {"kernel.py", "tires.py", "fastmath.py", "envs/path.py", "envs/layout.py"} <= task
    assert not {d for d in task if d.startswith("compiled/")}  # (the machinery: no compiled code)
    # every dependency's dependencies are there too (the closure)
    for name, ds in deps.items():
        for d in ds:
            assert set(deps.get(d, ())) <= set(ds), (name, d)
    assert set(_cache.digests()) == set(deps)


def test_the_build_leaves_numba_as_it_was():
    """aot's pycc settings hold inside the build only (no global patch of numba outlives it,
    an error inside included)."""
    import numba.pycc.compiler as pycc_compiler
    from numba.core.codegen import AOTCPUCodegen

    from fourws_gym.compiled import aot

    before = (AOTCPUCodegen._customize_tm_features, pycc_compiler.compile_extra)
    try:
        with aot._pycc_settings() as (_, options):
            assert pycc_compiler.compile_extra is not before[1] and options == {}
            assert AOTCPUCodegen._customize_tm_features is not before[0]
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert (AOTCPUCodegen._customize_tm_features, pycc_compiler.compile_extra) == before
