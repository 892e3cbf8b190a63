"""The code's shape, as the redesign of issue 20 measures it: sizes, long functions, import cycles,
module-global mutable state and what ``gps/evaluation.py`` takes from the algorithms.

    python benchmarks/structure.py [ROOT]

ROOT is a checkout (default: this one), so that two commits can be compared side by side.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

MAX_FUNCTION_LINES = 60
LQR_KERNELS = "gps/traj_opt/"  # the LQR kernels may be longer: one recursion reads best in one piece


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(tree: ast.Module, name: str, is_package: bool, known: set[str], lazy: bool) -> set[str]:
    """The modules of ``known`` a module imports when it is imported, and with ``lazy`` also inside
    its functions; ``from package import submodule`` is an import of the submodule alone."""
    found: set[str] = set()
    body = [node for node in tree.body if not isinstance(node, ast.If) or "TYPE_CHECKING" not in ast.unparse(node.test)]
    for node in (ast.walk(tree) if lazy else body):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_package else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            submodules = {f"{module}.{alias.name}" for alias in node.names} & known
            found |= submodules
            if len(submodules) < len(node.names):
                found.add(module)
    return found & known


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph.get(node, ()):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                item = stack.pop()
                on_stack.discard(item)
                component.append(item)
                if item == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(10000)
    for node in graph:
        if node not in index:
            visit(node)
    return found


def mutable_globals(tree: ast.Module) -> list[str]:
    """Module-level names bound to a list, dict or set display or call, and ``global`` statements."""
    names = []
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        value = getattr(node, "value", None)
        mutable = isinstance(value, (ast.List, ast.Dict, ast.Set, ast.ListComp, ast.DictComp, ast.SetComp)) or (
            isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id in ("list", "dict", "set"))
        if mutable:
            names += [ast.unparse(t) for t in targets if not ast.unparse(t).startswith("__")]
    for node in ast.walk(tree):
        if isinstance(node, ast.Global):
            names += [f"global {n}" for n in node.names]
    return names


def main(root: Path) -> None:
    sources = {path: path.read_text() for folder in ("gps", "agents") for path in sorted((root / folder).rglob("*.py"))}
    trees = {path: ast.parse(text) for path, text in sources.items()}
    known = {module_name(root, p) for p in trees if str(p.relative_to(root)).startswith("gps/")}
    graph, lazy_graph = {}, {}
    long_functions = []
    globals_found = []
    hand_type_checks = 0  # isinstance calls inside __post_init__: types a config checks by hand
    for path, tree in trees.items():
        relative = str(path.relative_to(root))
        if relative.startswith("gps/"):
            name = module_name(root, path)
            graph[name] = imports(tree, name, path.name == "__init__.py", known, lazy=False)
            lazy_graph[name] = imports(tree, name, path.name == "__init__.py", known, lazy=True)
            globals_found += [f"{relative}: {g}" for g in mutable_globals(tree)]
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES and not relative.startswith(LQR_KERNELS):
                    long_functions.append(f"{relative}:{node.lineno} {node.name} ({length} lines)")
                if node.name == "__post_init__":
                    hand_type_checks += sum(isinstance(call, ast.Call) and getattr(call.func, "id", None) == "isinstance"
                                            for call in ast.walk(node))
    evaluation = trees.get(root / "gps" / "evaluation.py")
    from_algorithms = sorted(f"{node.module}.{alias.name}" for node in ast.walk(evaluation)
                             if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("gps.algorithms")
                             for alias in node.names) if evaluation else []

    def lines(relative: str) -> str:
        path = root / relative
        return str(len(path.read_text().splitlines())) if path.exists() else "absent"

    print(f"gps/runner.py lines: {lines('gps/runner.py')}")
    print(f"README.md lines: {lines('README.md')}")
    for task in sorted((root / "agents" / "panda").glob("*.py")):
        print(f"{task.relative_to(root)} lines: {lines(str(task.relative_to(root)))}")
    print(f"gps/sampling/ package: {(root / 'gps' / 'sampling' / '__init__.py').exists()}")
    for label, edges in (("at import", graph), ("with imports inside functions", lazy_graph)):
        print(f"import cycles in gps/, {label}: {len(cycles(edges))}")
        for component in cycles(edges):
            print("  " + " <-> ".join(component))
    print(f"module-level mutable state in gps/: {len(globals_found)}")
    for item in globals_found:
        print("  " + item)
    print(f"functions over {MAX_FUNCTION_LINES} lines in gps/ and agents/ (LQR kernels aside): {len(long_functions)}")
    for item in long_functions:
        print("  " + item)
    print(f"isinstance checks in __post_init__ of gps/ and agents/: {hand_type_checks}")
    helpers = ("gps/checks.py", "gps/costs/_checks.py", "agents/checks.py")
    print("validation helper modules: " + ", ".join(h for h in helpers if (root / h).exists()))
    print(f"gps/evaluation.py imports from gps.algorithms: {len(from_algorithms)}")
    for item in from_algorithms:
        print("  " + item)


if __name__ == "__main__":
    main(Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else Path(__file__).resolve().parents[1])
