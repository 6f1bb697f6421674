"""Static (AST) checks that the firmware stays portable C-like Python.

Every function of the step modules, except the init-time ones listed below, must contain no
container creation (list/tuple/dict/set literals, comprehensions, generator expressions), no
float literal, no true division, and no use of float(), math or numpy. The whole firmware
package may import only the standard library, and never host/ or hil_sim/.
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest

FIRMWARE = pathlib.Path(__file__).resolve().parents[1] / "firmware"
#: modules with no code that runs in a step: configuration (tables and constants built at
#: import), the port's interface and the package marker; every other module of firmware/ is
#: checked, a new one included by default
CONFIGURATION_MODULES = {"__init__", "params", "frames", "commands", "port"}
STEP_MODULES = tuple(sorted(p.stem for p in FIRMWARE.glob("*.py")
                            if p.stem not in CONFIGURATION_MODULES))
#: functions that run only at init / configuration time (floats and containers allowed)
INIT_ONLY = {
    "fixmath": {"q8_from_float", "q12_from_float", "q16_from_float", "q24_from_float",
                "q30_from_float", "_from_float"},
    "dynamic_control": {"_integral_bound_q30", "_check_positive", "_check_positive_int"},
    "agent": {"_check_positive"},
    "e2e": {"_build_table"},
    # a run-time topology change reconfigures the node between two kinematic periods (sized
    # by NODE_N_MAX on an MCU); no control step calls it
    "node": {"_check_positive", "_change_topology"},
    "command_guard": {"guard_state"},
    "addressing": {"addr_state"},
}
FORBIDDEN_NODES = (ast.List, ast.Tuple, ast.Dict, ast.Set, ast.ListComp, ast.DictComp,
                   ast.SetComp, ast.GeneratorExp)


def step_functions(module: str):
    path = FIRMWARE / f"{module}.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.name == "__init__" or node.name in INIT_ONLY.get(module, set()):
                continue
            yield node


def violations(func: ast.FunctionDef) -> list[str]:
    found = []
    body = ast.Module(body=func.body, type_ignores=[])
    for node in ast.walk(body):
        if isinstance(node, FORBIDDEN_NODES):
            found.append(f"{type(node).__name__} at line {node.lineno}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, float):
            found.append(f"float literal {node.value} at line {node.lineno}")
        elif isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ast.Div):
            found.append(f"true division at line {node.lineno}")
        elif isinstance(node, ast.Name) and node.id in {"float", "math", "np", "numpy"}:
            found.append(f"{node.id} at line {node.lineno}")
    return found


def test_every_firmware_module_is_checked_or_named_configuration():
    assert "command_guard" in STEP_MODULES and "node" in STEP_MODULES
    assert CONFIGURATION_MODULES <= {p.stem for p in FIRMWARE.glob("*.py")}


@pytest.mark.parametrize("module", STEP_MODULES)
def test_step_functions_allocate_no_containers_and_use_no_floats(module: str):
    problems = {f.name: v for f in step_functions(module) if (v := violations(f))}
    assert problems == {}


def test_the_static_check_catches_what_it_forbids():
    bad = ast.parse("def f(a):\n    b = [a]\n    return a / 2.0 + math.sin(b[0])\n").body[0]
    found = violations(bad)
    assert any("List" in v for v in found)
    assert any("true division" in v for v in found)
    assert any("float literal" in v for v in found)
    assert any("math" in v for v in found)


def test_firmware_imports_only_the_standard_library():
    stdlib = set(sys.stdlib_module_names)
    for path in FIRMWARE.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name.split(".")[0] for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [(node.module or "").split(".")[0]]
            else:
                continue
            for name in names:
                assert name in stdlib or name in {"firmware", "__future__"}, (path.name, name)
