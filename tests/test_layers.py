"""The layers of pyproject.toml's [tool.importlinter] hold: `lint-imports` passes."""

import os
import subprocess
import sys

from tests.helpers import ROOT


def test_import_contracts_are_kept():
    lint = os.path.join(os.path.dirname(sys.executable), "lint-imports")
    done = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]


def test_no_two_modules_import_each_other_directly_or_in_a_loop():
    import grimp

    graph = grimp.build_graph("salas_ray", include_external_packages=False)
    modules = sorted(graph.modules)
    index, low, on_stack, stack, loops, counter = {}, {}, set(), [], [], [0]

    def visit(module):  # Tarjan's strongly connected components
        index[module] = low[module] = counter[0]
        counter[0] += 1
        stack.append(module)
        on_stack.add(module)
        for imported in sorted(graph.find_modules_directly_imported_by(module)):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in on_stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                loops.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in modules:
        if module not in index:
            visit(module)
    assert loops == [], f"modules that import each other (directly or in a loop): {loops}"


def test_importing_td3_registers_no_salas_env_and_imports_no_salas_module():
    code = ("import sys, gymnasium as gym, salas_ray.td3; "
            "print(sorted(k for k in gym.registry if k.startswith('salas/'))); "
            "print(sorted(m for m in sys.modules if m.startswith('salas_ray.') and not m.startswith('salas_ray.td3')"
            " and m != 'salas_ray.mujoco_snapshot'))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:2] == ["[]", "[]"]
    code = "import gymnasium as gym, salas_ray.envs; print('salas/ReacherTracker4-v3' in gym.registry)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=300).stdout.strip() == "True"  # importing the envs registers them
