"""The one error type of the bag tools: a one-line message naming the file and the problem.

No ROS here. Command-line tools print ``str(error)`` and exit with status 1, never a traceback.
"""

from __future__ import annotations

from pathlib import Path


class BagError(Exception):
    """A bag (folder or .mcap file) cannot be read or written as asked."""

    def __init__(self, path: Path | str | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f'{self.path}: {problem}' if self.path is not None else problem)
