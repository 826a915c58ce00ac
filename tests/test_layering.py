"""The layering rule, enforced: who may import whom among the packages under src/.

Walks every module of every package (ast, no import is run) and fails on

* an import of a sibling package the rule below does not allow;
* an import of a sibling package that is not at module level (an import inside a function
  hides a dependency until the moment it runs);
* a sibling package imported but not declared in the package's ``package.xml``.

The deployable agent (``crm_agent``) depends only on the contract: the robot model and wire
formats (``sapientino_contract``) and the task description (``automaton_monitor``'s DFA core),
never on the simulator (``sapientino_sim``), the recorder (``sapientino_bag``) or the trainers
(``sapientino_train``). test_realtime_eval.py runs the agent with only those packages on its
path.
"""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / 'src'

#: package -> the sibling packages it may import. The rule of the design brief: the agent that
#: runs on a robot needs only the contract; trainers that combine simulator, recordings and
#: learner live apart from it; the launcher starts everything.
ALLOWED: dict[str, set[str]] = {
    'sapientino_contract': set(),
    'automaton_monitor': {'sapientino_contract'},
    'crm_agent': {'sapientino_contract', 'automaton_monitor'},
    # the simulator; its map generator checks a map's task against the DFA core
    'sapientino_sim': {'sapientino_contract', 'automaton_monitor'},
    'sapientino_bag': {'sapientino_contract'},
    # a gymnasium env over the ROS graph: a client of the contract, like the agent
    'sapientino_gym': {'sapientino_contract', 'automaton_monitor'},
    'sapientino_viewer': {'sapientino_contract', 'automaton_monitor', 'sapientino_bag'},
    'sapientino_train': {'sapientino_contract', 'automaton_monitor', 'crm_agent',
                         'sapientino_sim', 'sapientino_bag'},
    'sapientino_launch': {'sapientino_contract', 'automaton_monitor', 'crm_agent',
                          'sapientino_sim', 'sapientino_bag', 'sapientino_train',
                          'sapientino_gym', 'sapientino_viewer'},
}


def packages() -> list[str]:
    return sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())


def closure(package: str) -> set[str]:
    """``package`` and every package it may import, directly or not."""
    seen, todo = set(), [package]
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += sorted(ALLOWED[name])
    return seen


def sibling_imports(package: str) -> list[tuple[Path, int, str, bool]]:
    """(file, line, imported sibling package, at module level) of every sibling import."""
    siblings = set(packages()) - {package}
    found = []
    for path in sorted((SRC / package / package).rglob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
        top_level = {id(node) for node in tree.body}
        # imports under a module-level try/if still run at import time
        for node in tree.body:
            if isinstance(node, (ast.Try, ast.If)):
                top_level |= {id(n) for n in ast.walk(node)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top in siblings:
                    found.append((path.relative_to(SRC), node.lineno, top,
                                  id(node) in top_level))
    return found


def declared(package: str) -> set[str]:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text.strip() for tag in ('depend', 'exec_depend', 'build_depend')
            for e in root.iter(tag) if e.text}


def test_every_package_has_a_rule():
    assert set(packages()) == set(ALLOWED), 'a package under src/ without a layering rule'


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_imports_follow_the_layering_rule(package):
    broken = [f'{path}:{line}: imports {top}' for path, line, top, _ in sibling_imports(package)
              if top not in ALLOWED[package]]
    assert not broken, f'{package} may import only {sorted(ALLOWED[package])}:\n' + '\n'.join(
        broken)


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_sibling_imports_are_at_module_level(package):
    hidden = [f'{path}:{line}: imports {top} inside a function or class'
              for path, line, top, top_level in sibling_imports(package) if not top_level]
    assert not hidden, '\n'.join(hidden)


@pytest.mark.parametrize('package', sorted(ALLOWED))
def test_imported_siblings_are_declared_in_package_xml(package):
    used = {top for _, _, top, _ in sibling_imports(package)}
    missing = sorted(used - declared(package))
    assert not missing, f'src/{package}/package.xml does not declare {missing}'


def test_the_agent_needs_neither_simulator_nor_recorder_nor_trainers():
    agent = closure('crm_agent')
    assert agent == {'crm_agent', 'sapientino_contract', 'automaton_monitor'}


def test_the_walker_sees_a_broken_rule(tmp_path, monkeypatch):
    """The checks above can fail: a module importing the simulator inside a function."""
    fake = tmp_path / 'src'
    for name in ('crm_agent', 'sapientino_sim'):
        (fake / name / name).mkdir(parents=True)
        (fake / name / 'package.xml').write_text('<package><name>%s</name></package>' % name)
    (fake / 'crm_agent' / 'crm_agent' / 'bad.py').write_text(
        'def f():\n    from sapientino_sim.simulator import Simulator\n')
    monkeypatch.setattr(__import__(__name__), 'SRC', fake)
    [(path, line, top, top_level)] = sibling_imports('crm_agent')
    assert (top, line, top_level) == ('sapientino_sim', 2, False)
    assert top not in ALLOWED['crm_agent'] and top not in declared('crm_agent')
