# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""The layout holds: imports run down the layers, no import has a side effect, sizes.

The layers (the package docstring draws them): model 0, estimation 1, sim and identify 2,
params 3, commands 4, nodes 5, tools 6. A module imports its own subpackage and the
layers below; io imports only io; errors, paths and entry import nothing of the package
when they load.
"""

import ast
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT

PKG = 'dcmotor_observer'
LAYERS = {'model': 0, 'estimation': 1, 'sim': 2, 'identify': 2, 'params': 3, 'commands': 4,
          'nodes': 5, 'tools': 6}
GROUND = ('errors', 'paths', 'entry')  # beside the layers: import nothing when they load
# function-level imports that run up a layer, each with its reason
UPWARD = {
    # a FieldError names the parameter a user writes: the catalogue is read when the
    # message is made, so that every layer can raise one
    (f'{PKG}.errors', f'{PKG}.params.schema'),
}
# The size rules, with today's exceptions: each may shrink, none may grow, no new one.
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
MAX_COMPLEXITY = 15
MODULES_OVER = {'io/bag.py': 1854, 'identify/fit.py': 1196, 'estimation/estimator.py': 787,
                'model/motors.py': 717,
                'sim/simulation.py': 646}
FUNCTIONS_OVER = {
    'identify/fit.py:_regular': 79, 'identify/fit.py:_prepare': 79,
    'identify/fit.py:_mechanics': 157, 'identify/fit.py:_electrics': 116,
    'identify/fit.py:_observer_noise': 115, 'model/motors.py:_field': 62,
    'model/contraction.py:certify': 86, 'model/tuning.py:_refine': 64,
    'model/tuning.py:_auto_gain': 75,
    'nodes/observer_node.py:__init__': 76, 'nodes/observer_node.py:_on_set_parameters': 62,
    'tools/demo.py:run_demo': 81,
    'estimation/estimator.py:process': 71, 'io/bag.py:_streamed': 69,
    'io/bag.py:_columns_fast': 61, 'io/bag.py:_emit': 62, 'commands/cli.py:parser': 74,
    'io/csvtext.py:format_g10': 71, 'commands/replay.py:replay': 101,
    'commands/identify_bag.py:identify_bag': 87, 'commands/fleet.py:run_fleet': 69}
COMPLEX = {'commands/identify_bag.py:identify_bag': 16, 'identify/fit.py:_mechanics': 30,
           'identify/fit.py:_observer_noise': 22, 'io/bag.py:_read_summary': 18,
           'io/bag.py:BagReader._streamed': 20,
           'model/motors.py:MotorParameters.__post_init__': 17,
           'model/tuning.py:_auto_gain': 17,
           'params/paramfile.py:check_value': 24, 'tools/demo.py:run_demo': 16}


def _modules():
    base = os.path.join(ROOT, PKG)
    for dirpath, _, files in os.walk(base):
        for f in sorted(files):
            if f.endswith('.py'):
                path = os.path.join(dirpath, f)
                rel = os.path.relpath(path, base)
                name = '.'.join([PKG] + rel[:-3].split(os.sep))
                yield rel, (name[:-len('.__init__')] if f == '__init__.py' else name), path


def _imports(name: str, path: str, tree: ast.AST):
    """Yield (imported module of the package, at module level) for every import."""
    package = name if path.endswith('__init__.py') else name.rpartition('.')[0]
    top = set(id(n) for n in tree.body)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            if mod == PKG or mod.startswith(PKG + '.'):
                targets = [mod] if node.module else [f'{mod}.{a.name}' for a in node.names]
                for t in targets:
                    yield t, id(node) in top
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith(PKG + '.'):
                    yield a.name, id(node) in top


def _where(module: str):
    """Return (subpackage or ground module, layer) of a module of the package."""
    parts = module.split('.')
    if len(parts) == 1:
        return '', None
    sub = parts[1]
    return sub, LAYERS.get(sub)


def test_imports_run_down_the_layers():
    """Every import of the package goes to the module's own subpackage or a lower layer."""
    wrong = []
    for rel, name, path in _modules():
        tree = ast.parse(open(path).read())
        sub, layer = _where(name)
        for target, at_load in _imports(name, path, tree):
            tsub, tlayer = _where(target)
            if (name, target) in UPWARD or target == PKG:
                continue
            if sub == 'io':
                ok = tsub == 'io'
            elif sub in GROUND or name == PKG:
                ok = not at_load or name == PKG
            elif sub == '__main__':
                ok = tsub == 'entry'
            elif tsub in GROUND or tsub == 'io':
                ok = True
            else:
                ok = layer is not None and tlayer is not None and (
                    tsub == sub or tlayer < layer)
            if not ok:
                wrong.append(f'{rel} imports {target}')
    assert not wrong, '\n'.join(wrong)


def test_the_layer_rule_catches_an_upward_import():
    """The check above, on a model module that imports a command: it is named."""
    tree = ast.parse('from ..commands.replay import replay\n')
    got = list(_imports(f'{PKG}.model.motors', 'model/motors.py', tree))
    assert got == [(f'{PKG}.commands.replay', True)]
    assert _where(got[0][0])[1] > _where(f'{PKG}.model.motors')[1]


def test_importing_any_module_has_no_side_effect():
    """Import every module in a fresh process: no signal handler, environment variable,
    thread or working-directory change appears."""
    names = [name for _, name, _ in _modules() if not name.endswith('__main__')]
    code = (
        'import json, os, signal, sys, threading\n'
        'env, cwd = dict(os.environ), os.getcwd()\n'
        'sigs = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}\n'
        'threads = threading.active_count()\n'
        'import importlib\n'
        f'for n in {names!r}:\n'
        '    importlib.import_module(n)\n'
        'print(json.dumps({\n'
        '    "env": sorted(set(os.environ.items()) ^ set(env.items())),\n'
        '    "signals": [str(s) for s in sigs if signal.getsignal(s) is not sigs[s]],\n'
        '    "threads": threading.active_count() - threads, "cwd": os.getcwd() != cwd}))\n')
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, '-c', code], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {'env': [], 'signals': [], 'threads': 0, 'cwd': False}, got


def test_every_subpackage_declares_what_it_holds():
    """Each subpackage's __all__ names exactly its modules (and nothing that is missing)."""
    base = os.path.join(ROOT, PKG)
    for sub in sorted(LAYERS) + ['io']:
        init = os.path.join(base, sub, '__init__.py')
        tree = ast.parse(open(init).read())
        declared = [ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                    and any(getattr(t, 'id', '') == '__all__' for t in n.targets)]
        assert declared, f'{sub}/__init__.py has no __all__'
        modules = sorted(f[:-3] for f in os.listdir(os.path.join(base, sub))
                         if f.endswith('.py') and f != '__init__.py')
        assert sorted(declared[0]) == modules, sub


def _functions(tree):
    """Yield (qualified name, node) of every function, methods as Class.method."""
    def walk(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield prefix + child.name, child
                yield from walk(child, prefix + child.name + '.')
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, prefix + child.name + '.')
    yield from walk(tree, '')


def test_modules_and_functions_stay_within_their_size():
    """No module over 600 lines, no function over 60, but today's listed ones (no growth)."""
    wrong = []
    over_modules, seen_functions = set(), set()
    for rel, _, path in _modules():
        rel = rel.replace(os.sep, '/')
        lines = len(open(path).read().splitlines())
        limit = MODULES_OVER.get(rel, MAX_MODULE_LINES)
        if lines > MAX_MODULE_LINES:
            over_modules.add(rel)
        if lines > limit:
            wrong.append(f'{rel}: {lines} lines > {limit}')
        for qual, node in _functions(ast.parse(open(path).read())):
            key = f'{rel}:{node.name}'
            n = node.end_lineno - node.lineno + 1
            limit = FUNCTIONS_OVER.get(key, MAX_FUNCTION_LINES)
            if n > MAX_FUNCTION_LINES:
                seen_functions.add(key)
            if n > limit:
                wrong.append(f'{key} ({qual}): {n} lines > {limit}')
    assert not wrong, '\n'.join(wrong)
    # an exception that is no longer needed is removed from its list
    assert set(MODULES_OVER) == over_modules, set(MODULES_OVER) ^ over_modules
    assert set(FUNCTIONS_OVER) == seen_functions, set(FUNCTIONS_OVER) ^ seen_functions


def test_cyclomatic_complexity_stays_at_most_15():
    """flake8's mccabe count: at most 15, but today's listed functions (no growth)."""
    pytest.importorskip('mccabe')
    import mccabe
    wrong, over = [], set()
    for rel, _, path in _modules():
        rel = rel.replace(os.sep, '/')
        visitor = mccabe.PathGraphingAstVisitor()
        visitor.preorder(ast.parse(open(path).read()), visitor)
        for graph in visitor.graphs.values():
            cc = graph.complexity()
            key = f'{rel}:{graph.entity}'
            if cc > MAX_COMPLEXITY:
                over.add(key)
                if cc > COMPLEX.get(key, MAX_COMPLEXITY):
                    wrong.append(f'{key}: complexity {cc} > {COMPLEX.get(key, 15)}')
    assert not wrong, '\n'.join(wrong)
    assert over == set(COMPLEX), over ^ set(COMPLEX)
