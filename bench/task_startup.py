"""Start-up time of a task (``Task.from_task_string``) in fresh processes, cold and warm cache.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/task_startup.py'

For every task string it runs two fresh Python processes on an empty cache directory of its
own (``SAPIENTINO_DFA_CACHE``): the first translates (or builds a colour list directly) and
stores, the second reads the cache. Times are wall seconds of the import of
``automaton_monitor.task`` plus ``Task.from_task_string`` in that process. For comparison a
third process times flloat's own ``to_automaton`` on the same formula (what every process paid
before: the previous construction), unless ``--no-flloat``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

TASKS = ('blue,red,yellow,green,pink,orange',
         'F(blue & X F(red & X F(yellow & X F green)))',
         '<!blue*; blue; !red*; red; !yellow*; yellow; !green*; green>end',
         'G(!yellow) & F(blue & X F green)')

CHILD = '''
import sys, time
start = time.monotonic()
from automaton_monitor.task import Task
imported = time.monotonic()
task = Task.from_task_string(sys.argv[1])
done = time.monotonic()
print(f'{done - start:.3f} {done - imported:.3f} {task.n_states}')
'''

FLLOAT = '''
import sys, time
from automaton_monitor.formula import classify_task, parse_formula
parsed = parse_formula(classify_task(sys.argv[1]))
start = time.monotonic()
parsed.to_automaton()
print(f'{time.monotonic() - start:.3f}')
'''


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('tasks', nargs='*', default=list(TASKS))
    parser.add_argument('--no-flloat', action='store_true',
                        help="skip timing flloat's own to_automaton")
    args = parser.parse_args(argv)
    print('| task | states | first process: total s (call s) | second process: total s '
          "(call s) | flloat's to_automaton s |")
    print('|---|---|---|---|---|')
    for task in args.tasks:
        with tempfile.TemporaryDirectory(prefix='dfa-cache-') as directory:
            env = dict(os.environ, SAPIENTINO_DFA_CACHE=directory)
            cells = []
            for _ in range(2):
                out = subprocess.run([sys.executable, '-c', CHILD, task], env=env, check=True,
                                     capture_output=True, text=True).stdout.split()
                cells.append(f'{float(out[0]):.2f} ({float(out[1]):.2f})')
                states = out[2]
            reference = '-'
            if not args.no_flloat:
                reference = subprocess.run([sys.executable, '-c', FLLOAT, task], env=env,
                                           check=True, capture_output=True,
                                           text=True).stdout.strip()
        print(f'| `{task}` | {states} | {cells[0]} | {cells[1]} | {reference} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
