"""How every node of the system starts, spins and stops: one ``main()`` for all of them.

The only module of this package that imports rclpy. A node's ``main`` is::

    def main(args=None):
        run_node('sim_node', SimNode, args, config_errors=(ConfigError,))

:func:`run_node` initialises rclpy, builds the node, spins it, and in every case destroys it
and shuts rclpy down. A configuration error (one of ``config_errors``) prints
``program: message`` to stderr and exits with ``config_status``; Ctrl-C exits cleanly (status
0). ``close(node, interrupted)`` runs before the node is destroyed, whatever ended the spin (a
recorder closes its bag, the agent saves its checkpoint and summary).

Ctrl-C: by default rclpy's handler shuts the context down and the spin ends. A SIGINT that
lands while rclpy's C++ take builds a Python message surfaces as a RuntimeError, or as a
SystemError caused by the KeyboardInterrupt; both count as Ctrl-C. With
``ctrl_c_sets_flag=True`` the SIGINT only sets a flag that ``spin(node, stop_requested)``
checks between callbacks, so nothing is interrupted half-way (the agent's checkpoint must be
saved from a consistent learner).
"""

from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

Spin = Callable[[Node, Callable[[], bool]], None]
"""(node, stop_requested) -> None: spin until done or ``stop_requested()``."""


def spin_forever(node: Node, stop_requested: Callable[[], bool]) -> None:
    """The default: ``rclpy.spin`` until shutdown."""
    rclpy.spin(node)


def run_node(program: str, make_node: Callable[[], Node], args: list[str] | None = None, *,
             config_errors: tuple[type[BaseException], ...] = (), config_status: int = 2,
             spin: Spin = spin_forever,
             close: Callable[[Node, bool], None] | None = None,
             exit_status: Callable[[Node], int] | None = None,
             ctrl_c_sets_flag: bool = False) -> None:
    """Run the node ``make_node()`` (see the module docstring); exits with the status."""
    options = SignalHandlerOptions.NO if ctrl_c_sets_flag else SignalHandlerOptions.ALL
    rclpy.init(args=args, signal_handler_options=options)
    sigint: list[int] = []
    previous = None
    if ctrl_c_sets_flag:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: sigint.append(signum))
    node = None
    code = 0
    interrupted = False
    try:
        node = make_node()
        spin(node, lambda: bool(sigint))
        interrupted = bool(sigint)
        code = exit_status(node) if exit_status is not None else 0
    except config_errors as error:
        print(f'{program}: {error}', file=sys.stderr)
        code = config_status
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    except (RuntimeError, SystemError) as error:
        # A take already under way when SIGINT shut the context down fails with a
        # RuntimeError instead of ExternalShutdownException, or with a SystemError caused by
        # the KeyboardInterrupt when it lands in a message constructor the C++ take called.
        if rclpy.ok() and not isinstance(error.__cause__, KeyboardInterrupt):
            raise
        interrupted = True
    finally:
        if node is not None:
            if close is not None:
                close(node, interrupted)
            node.destroy_node()
        rclpy.try_shutdown()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if code:
        sys.exit(code)
