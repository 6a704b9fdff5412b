"""The house's layout: the import graph of hasd_jax/, envs_mjx/, experiments/ and benchmarks/ (the
imports of `if __name__ == "__main__":` blocks included) has no cycle, no module imports a `__main__`,
an experiment module's script block only calls its own main (experiments/__main__.py: the registry's,
which nothing else in experiments/ imports), the library imports neither its experiments nor its
benchmarks, the trainer imports nothing from the labeling app, and no module but hasd_jax/rundir.py
spells a run directory's file names."""
import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("hasd_jax", "envs_mjx", "experiments", "benchmarks")
ENTRY_PACKAGES = ("experiments",)  # whose script blocks are entry points and nothing else
REGISTRY = "experiments.registry"
# names only a run directory has; a string holding one (alone or as a path component) spells a run-dir path
RUN_DIR_NAMES = {"config.json", "metrics.jsonl", "episodes.jsonl", "checkpoints", "rollouts.npz", "sharding.json", "labeling_live",
                 "experiment_done.json", "eval_sampled"}
# folders and files inside a run, which other words share: a path only where os.path.join is given them
RUN_DIR_PARTS = {"eval", "plots", "labeling", "metrics.json"}
ALLOWED = {
    ("hasd_jax/rundir.py", None),  # the one module that spells them
    ("experiments/downstream.py", "config.json"),  # the results folder's config.json, not a run directory's
    ("experiments/registry.py", "config.json"),  # the same, in the list of nav2d_downstream's outputs
}


def _modules() -> dict[str, str]:
    """module name -> file, for every .py file of the packages."""
    out = {}
    for pkg in PACKAGES:
        for root, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    path = os.path.join(root, f)
                    rel = os.path.relpath(path, ROOT)[:-3].split(os.sep)
                    name = ".".join(rel[:-1] if rel[-1] == "__init__" else rel)
                    out[name] = path
    return out


def _runtime_nodes(tree: ast.AST):
    """Every node of a module but those under `if TYPE_CHECKING:` (never run). An import under
    `if __name__ == "__main__":` counts: it runs whenever the module is a script."""
    def skip(node):
        return isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")

    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(c for c in ast.iter_child_nodes(node) if not skip(c))


def import_graph() -> dict[str, set[str]]:
    """module -> the modules of the packages it imports (an import of a package's submodule is an edge
    to that submodule; the implicit import of its parent packages is not counted)."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        edges = set()
        for node in _runtime_nodes(ast.parse(open(path).read())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                           for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t in mods and t != name}
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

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


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert {"hasd_jax.runner", "envs_mjx", "experiments.registry", "benchmarks.bench"} <= set(graph)
    assert cycles(graph) == []


def test_no_module_imports_a_main_module():
    graph = import_graph()
    assert [(name, e) for name, edges in sorted(graph.items()) for e in sorted(edges)
            if e.rpartition(".")[2] == "__main__"] == []


def test_only_the_experiments_entry_imports_the_registry():
    assert [name for name, edges in sorted(import_graph().items()) if REGISTRY in edges] == ["experiments.__main__"]


def _is_main_block(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and ast.unparse(node.test).replace("'", '"') == '__name__ == "__main__"'


def _entry_call(stmt: ast.stmt) -> ast.Call | None:
    """The call a script block's one statement makes: `f(...)` or `sys.exit(f(...))`."""
    call = stmt.value if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call) else None
    if call is not None and ast.unparse(call.func) == "sys.exit" and len(call.args) == 1:
        call = call.args[0] if isinstance(call.args[0], ast.Call) else None
    return call


def entry_problems(path: str, registry_main: bool = False) -> list[str]:
    """What is wrong with a module's `if __name__ == "__main__":` blocks (empty: nothing). Each may only
    be `sys.exit(main(...))` (or `main(...)`) with constant arguments, `main` the module's own function,
    or the registry's where `registry_main` (experiments/__main__.py)."""
    tree = ast.parse(open(path).read())
    own = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    registry = {a.asname or a.name for n in tree.body if isinstance(n, ast.ImportFrom) and n.module == REGISTRY
                for a in n.names} if registry_main else set()
    bad = []
    for block in (n for n in tree.body if _is_main_block(n)):
        call = _entry_call(block.body[0]) if len(block.body) == 1 and not block.orelse else None
        args = [*(call.args if call else []), *(k.value for k in (call.keywords if call else []))]
        if call is None or ast.unparse(call.func) != "main" or not all(isinstance(x, ast.Constant) for x in args):
            bad.append(f"line {block.lineno}: the block does more than call main")
        elif "main" not in own | registry:
            bad.append(f"line {block.lineno}: main is not this module's own")
    return bad


@pytest.mark.parametrize("pkg", ENTRY_PACKAGES)
def test_script_blocks_only_call_their_own_main(pkg):
    bad = []
    for name, path in _modules().items():
        if name.startswith(pkg):
            bad += [f"{os.path.relpath(path, ROOT)}: {p}" for p in entry_problems(path, name == f"{pkg}.__main__")]
    assert bad == []


@pytest.mark.parametrize("block, problem", [
    ("def main(argv=None, prog='x'):\n    return 0\n\nif __name__ == '__main__':\n"
     "    sys.exit(main(prog='y'))\n", None),
    ("from experiments.registry import main\n\nif __name__ == '__main__':\n    sys.exit(main())\n", "own"),
    ("def main():\n    return 0\n\nif __name__ == '__main__':\n    from experiments.registry import main as m\n"
     "    sys.exit(m())\n", "more than"),
    ("def main(argv):\n    return 0\n\nif __name__ == '__main__':\n    sys.exit(main(sys.argv[2:]))\n", "more than"),
])
def test_the_entry_check_sees_a_block_that_does_more(tmp_path, block, problem):
    path = tmp_path / "m.py"
    path.write_text(block)
    found = entry_problems(str(path))
    assert (found == []) if problem is None else (len(found) == 1 and problem in found[0])


def test_the_known_cycle_finder_finds_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_library_imports_no_experiment_benchmark_or_app_it_should_not():
    graph = import_graph()
    for name, edges in graph.items():
        if name.startswith(("hasd_jax", "envs_mjx")):
            assert not {e for e in edges if e.startswith(("experiments", "benchmarks"))}, name
        if name.startswith("envs_mjx"):
            assert not {e for e in edges if e.startswith("hasd_jax")}, name
    # the trainer and the runner take their teachers as functions: nothing from the labeling app
    for name in ("hasd_jax.train", "hasd_jax.runner", "hasd_jax.loop"):
        assert not {e for e in graph[name] if e.startswith("hasd_jax.labeling")}, name


def test_the_trainer_has_no_method_name_checks():
    src = open(os.path.join(ROOT, "hasd_jax", "train.py")).read()
    assert "method.name" not in src


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def run_dir_spellings(path: str) -> list[tuple[int, str]]:
    """(line, name) of every run-directory name a module's code spells (docstrings and comments aside)."""
    tree = ast.parse(open(path).read())
    docs = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            for name in RUN_DIR_NAMES:
                if node.value == name or name in node.value.replace("\\", "/").split("/"):
                    found.append((node.lineno, name))
        if isinstance(node, ast.Call) and ast.unparse(node.func) == "os.path.join":
            for arg in node.args:
                if isinstance(arg, ast.Constant) and arg.value in RUN_DIR_PARTS:
                    found.append((arg.lineno, arg.value))
    return found


@pytest.mark.parametrize("pkg", PACKAGES)
def test_only_rundir_spells_run_directory_paths(pkg):
    bad = []
    for name, path in _modules().items():
        rel = os.path.relpath(path, ROOT)
        if not name.startswith(pkg) or (rel, None) in ALLOWED:
            continue
        bad += [f"{rel}:{line}: {word}" for line, word in run_dir_spellings(path) if (rel, word) not in ALLOWED]
    assert bad == []


def test_the_spelling_check_sees_a_path():
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write('"""A doc naming metrics.jsonl."""\nimport os\np = os.path.join("g", "eval", "x")\nq = "r/checkpoints"\n')
    try:
        assert sorted(run_dir_spellings(f.name)) == [(3, "eval"), (4, "checkpoints")]
    finally:
        os.remove(f.name)
