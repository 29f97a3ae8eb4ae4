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
import re
import subprocess
import sys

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
# (Cyclomatic complexity <= 15: flake8's max-complexity in setup.cfg, test_lint.)
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
MODULES_OVER: dict = {}
FUNCTIONS_OVER: dict = {}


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


# Twin names: X beside X_one / X_block / X_fast ... (or X and Xs) in one class or module.
# Each such group is a driver over one definition (a member calls another), or its
# members all call the one definition named here: no rule is written twice.
_TWIN = re.compile(r'^_?(?P<stem>[a-z0-9_]+?)_(one|block|blocks|many|fast|slow|batch|single|'
                   r'scalar|array|arrays|vector|run)$')
SHARED = {
    'model/design.py:ObserverDesign.physical': '_load_torque',
    'model/motors.py:ObserverModel.physical': 'physical',  # SignalMaps.physical over xp
    'model/system.py:OutputInjectionSystem.g': 'g_columns',  # the injection over xp
    'estimation/checks.py:OutlierGate.screen': 'outlier',  # the gate's one formula
    'estimation/timing.py:Clock.time': 'periods',  # the regular clock's one count
    'io/cdr.py:float64_value': 'FLOAT64_DATA',  # Float64's layout, one message or rows
}
# The one second implementation allowed: the columnar reader of MCAP chunks (the replay's
# speed), beside the message-by-message one; the test that holds them equal.
FAST_PATHS = {
    'io/column_read.py:_ColumnReading.columns': ('test_bagio.py',
                                                 'test_columns_equal_messages_on_our_bags'),
}


def _calls(f):
    """Return the names f calls: ('own', name) for self.name / cls.name / name, else name.

    The module constants it reads (UPPER_CASE names) count too: a layout shared as data.
    """
    out = set()
    for c in ast.walk(f):
        if isinstance(c, ast.Name) and c.id.isupper() and isinstance(c.ctx, ast.Load):
            out.add(c.id)
        if isinstance(c, ast.Call):
            if isinstance(c.func, ast.Name):
                out.add(('own', c.func.id))
            elif isinstance(c.func, ast.Attribute):
                own = isinstance(c.func.value, ast.Name) and c.func.value.id in ('self', 'cls')
                out.add(('own', c.func.attr) if own else c.func.attr)
    return out


def _reach(calls):
    """Return, per function of a scope, what it calls directly or through the scope's own."""
    out = {}
    for name in calls:
        seen, todo = set(), [name]
        while todo:
            for c in calls[todo.pop()]:
                if c not in seen:
                    seen.add(c)
                    if isinstance(c, tuple) and c[1] in calls:
                        todo.append(c[1])
        out[name] = seen - {('own', name)}
    return out


def _twins(tree):
    """Yield (scope, stem, {name: what it reaches}) of every group of twin names."""
    scopes = [tree] + [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
    for scope in scopes:
        funcs = [f for f in scope.body if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))]
        stems = {}
        for f in funcs:
            m = _TWIN.match(f.name)
            stems[f.name] = m.group('stem') if m else f.name.lstrip('_')
        singular = set(stems.values())
        reach = _reach({f.name: _calls(f) for f in funcs})
        groups = {}
        for f in funcs:
            stem = stems[f.name]
            stem = stem[:-1] if stem.endswith('s') and stem[:-1] in singular else stem
            groups.setdefault(stem, {})[f.name] = reach[f.name]
        for stem, members in groups.items():
            if len(members) > 1:
                yield getattr(scope, 'name', ''), stem, members


def _leaves(members):
    """Return the members that call no other member: the definitions of the group."""
    return sorted(n for n, calls in members.items()
                  if not {('own', m) for m in members if m != n} & calls)


def test_no_rule_is_written_twice_under_twin_names():
    """A name pair like step / step_one is one definition and its driver, never two."""
    wrong, used = [], set()
    for rel, _, path in _modules():
        rel = rel.replace(os.sep, '/')
        for scope, stem, members in _twins(ast.parse(open(path).read())):
            leaves = _leaves(members)
            if len(leaves) <= 1:
                continue  # one definition, the others drive it
            key = f'{rel}:{scope + "." if scope else ""}{stem}'
            used.add(key)
            if key in FAST_PATHS:
                test_file, test_name = FAST_PATHS[key]
                source = open(os.path.join(ROOT, 'test', test_file)).read()
                if f'def {test_name}(' not in source:
                    wrong.append(f'{key}: the test {test_file}::{test_name} is gone')
                continue
            shared = SHARED.get(key)
            if shared is None or not all(shared in {c[1] if isinstance(c, tuple) else c
                                                    for c in members[n]} for n in leaves):
                wrong.append(f'{key}: {sorted(leaves)} call no common definition'
                             + (f' ({shared!r} declared)' if shared else ''))
    assert not wrong, '\n'.join(wrong)
    assert used == set(SHARED) | set(FAST_PATHS), used ^ (set(SHARED) | set(FAST_PATHS))


def test_the_twin_rule_names_a_second_implementation():
    """Two drivers that each write the rule out are named; a shared formula passes."""
    twice = ast.parse('class A:\n def check(self, x):\n  return x > 1\n'
                      ' def check_one(self, x):\n  return x > 1\n')
    (_, stem, members), = _twins(twice)
    assert stem == 'check' and _leaves(members) == ['check', 'check_one']
    once = ast.parse('class A:\n def check(self, x):\n  return self.check_one(x)\n'
                     ' def check_one(self, x):\n  return x > 1\n')
    (_, _, members), = _twins(once)
    assert _leaves(members) == ['check_one']
    through = ast.parse('class A:\n def check(self, x):\n  return self._all([x])[0]\n'
                        ' def _all(self, xs):\n  return self.checks(xs)\n'
                        ' def checks(self, xs):\n  return [x > 1 for x in xs]\n')
    (_, _, members), = _twins(through)
    assert _leaves(members) == ['checks']  # check drives checks through _all
    dispatch = ast.parse('def f(x):\n return f_fast(x) if x else f_slow(x)\n'
                         'def f_fast(x):\n return 1\ndef f_slow(x):\n return 1\n')
    (_, _, members), = _twins(dispatch)
    assert _leaves(members) == ['f_fast', 'f_slow']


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
