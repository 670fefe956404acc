"""benchmark/'s rooms import one way (ARCHITECTURE.md, "Rooms"): names, execution, stats, study, record, planning,
running, then what sits on top (golden, then api, and the command line on the api; the speed scripts are outside
the package, in perf/). No module imports itself back through others (no circle, also inside a room). An import
at run time, also one inside a function, counts; one under `if TYPE_CHECKING:` is an annotation's and does not."""

from __future__ import annotations

import ast
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmark"
ORDER = ["names", "execution", "stats", "study", "record", "planning", "running"]  # each imports only those before it (and itself)


def _runtime_imports(tree: ast.AST, names: bool = False) -> list[str]:
    """Every benchmark.* module a file imports, skipping the bodies of `if TYPE_CHECKING:` (with `names`, each
    name a `from` import takes: `from benchmark.study import analysis` -> benchmark.study.analysis)."""
    found: list[str] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "benchmark":
            found.extend(f"benchmark.{a.name}" if node.module == "benchmark" else
                         f"{node.module}.{a.name}" if names else node.module for a in node.names)
        elif isinstance(node, ast.Import):
            found.extend(a.name for a in node.names if a.name.split(".")[0] == "benchmark")
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _room(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_module_of_benchmark_is_in_a_room_or_on_top() -> None:
    on_top = {"__init__", "__main__", "api", "golden", "cli", "reference", "studies", "names"}
    loose = {p.stem for p in BENCHMARK.glob("*.py")} | {p.name for p in BENCHMARK.iterdir() if p.is_dir()}
    assert loose - {"__pycache__"} <= on_top | set(ORDER), "a module outside the rooms: place it and say where"


def test_the_rooms_import_one_way() -> None:
    wrong = []
    for room in ORDER:
        files = [BENCHMARK / "names.py"] if room == "names" else sorted((BENCHMARK / room).glob("*.py"))
        assert files, room
        for path in files:
            for module in _runtime_imports(ast.parse(path.read_text())):
                target = _room(module)
                if target not in ORDER or ORDER.index(target) > ORDER.index(room):
                    wrong.append(f"{path.relative_to(BENCHMARK.parent)} imports {module}")
    assert not wrong, "imports against the rooms' order " + " < ".join(ORDER) + ": " + "; ".join(wrong)


def _module_graph() -> dict[str, set[str]]:
    """benchmark module -> the benchmark modules it imports at run time (a name taken from a module: that module;
    a module taken from a package: that module)."""
    modules = {".".join(p.relative_to(BENCHMARK.parent).with_suffix("").parts).removesuffix(".__init__"): p
               for p in BENCHMARK.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        graph[module] = set()
        for target in _runtime_imports(ast.parse(path.read_text()), names=True):
            while target not in modules:
                target = target.rpartition(".")[0]
            if target not in {module, "benchmark"}:
                graph[module].add(target)
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: every module that reaches itself again, with the path back."""
    found = []
    for start in sorted(graph):
        seen, todo = set(), [(start, [start])]
        while todo:
            module, path = todo.pop()
            for target in sorted(graph[module]):
                if target == start:
                    found.append([*path, start])
                elif target not in seen:
                    seen.add(target)
                    todo.append((target, [*path, target]))
    return found


def test_no_module_imports_itself_back() -> None:
    circles = _circles(_module_graph())
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_command_line_sits_on_the_api_and_names_is_strings_only() -> None:
    graph = _module_graph()
    assert not {m for m in graph["benchmark.api"] if m.startswith("benchmark.cli")}, "benchmark.api imports the CLI"
    assert "benchmark.api" in graph["benchmark.cli.run"] and "benchmark.api" in graph["benchmark.cli.report"]
    names = ast.parse((BENCHMARK / "names.py").read_text())
    imports = [n for n in ast.walk(names) if isinstance(n, ast.Import | ast.ImportFrom)]
    # The vocabulary and the one pattern every name is matched against (the standard library's re): nothing else.
    assert [ast.unparse(n) for n in imports] == ["from __future__ import annotations", "import re"], "names.py imports"


def test_the_circle_check_sees_a_circle() -> None:
    assert _circles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b", "a"], ["b", "a", "b"]]
    assert not _circles({"a": {"b"}, "b": set()})


def test_the_check_sees_a_lazy_import_against_the_order() -> None:
    tree = ast.parse("def f():\n    from benchmark.record.tracking import StudyRecord\n"
                     "if TYPE_CHECKING:\n    from benchmark.running.invocation import run_study\n")
    assert _runtime_imports(tree) == ["benchmark.record.tracking"]
