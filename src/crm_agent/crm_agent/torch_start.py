"""Keep torch from importing its compiler (``torch._dynamo``) where nothing is compiled.

torch's optimisers mark their methods and update functions as "not to be compiled" with a
wrapper (``torch._compile._disable_dynamo``) that imports ``torch._dynamo`` on its first call to
build the "disabled" version of the function: 2.5 s of CPU in every process that builds a
:class:`~crm_agent.learner.Learner` (cProfile of ``agent_node``'s start-up, torch 2.15: more than
half of the graph's start-up, and of every test that starts an agent). The marker only matters
under ``torch.compile``, which this project never uses; outside it the disabled version calls
the function itself. :func:`skip_dynamo_import` gives every such wrapper in ``torch.optim`` that
function as its disabled version, so its first call runs the function directly, as every later
call would. A torch without the wrapper, or one where it looks otherwise, is left as it is
(then the import happens as before: slower, not wrong).
"""

from __future__ import annotations

import sys
import types

import torch
import torch.optim

_done = False


def _disabled_target(function, inner) -> types.FunctionType | None:
    """The function a ``_disable_dynamo`` wrapper (code object ``inner``) stands for, if
    ``function`` is one."""
    if not isinstance(function, types.FunctionType):
        return None
    if function.__code__ is inner and function.__closure__:
        cells = dict(zip(function.__code__.co_freevars, function.__closure__))
        target = cells.get('fn')
        target = target.cell_contents if target is not None else None
        return target if isinstance(target, types.FunctionType) else None
    return None


def _inner_code():
    """The code object every ``_disable_dynamo`` wrapper runs; None where torch has none."""
    marker = getattr(getattr(torch, '_compile', None), '_disable_dynamo', None)
    if marker is None:
        return None
    try:
        return marker(lambda: None).__code__
    except TypeError:
        return None


def _wrappers(function) -> list:
    """``function`` and the functions its closure holds (``maybe_fallback`` of the optimisers'
    update functions holds its wrapper there)."""
    found = [function]
    for cell in getattr(function, '__closure__', None) or ():
        try:
            found.append(cell.cell_contents)
        except ValueError:      # an empty cell
            pass
    return found


def skip_dynamo_import() -> int:
    """Mark the ``torch.optim`` wrappers (once per process); returns how many were marked."""
    global _done
    inner = None if _done or 'torch._dynamo' in sys.modules else _inner_code()
    _done = True
    if inner is None:
        return 0
    marked = 0
    for module in [m for m in vars(torch.optim).values()
                   if isinstance(m, types.ModuleType)] + [torch.optim]:
        for value in list(vars(module).values()):
            members = list(vars(value).values()) if isinstance(value, type) else [value]
            for member in members:
                for function in _wrappers(member):
                    target = _disabled_target(function, inner)
                    if target is not None and not hasattr(target, '__dynamo_disable'):
                        target.__dynamo_disable = target
                        marked += 1
    return marked
