"""Load-time problems, each pinned to a place in a tree file."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Diagnostic:
    """One problem found while loading: where it is and what is wrong."""

    file: str
    line: int  # 1-based; 0 when unknown
    column: int  # 1-based; 0 when unknown
    message: str
    path: str = ""  # the node's path, when the problem belongs to a node
    severity: str = "error"  # or "warning"

    def __str__(self) -> str:
        where = self.file
        if self.line:
            where += f":{self.line}:{self.column}" if self.column else f":{self.line}"
        node = f" [{self.path}]" if self.path else ""
        return f"{where}: {self.severity}:{node} {self.message}"


class TreeLoadError(Exception):
    """A tree file (or one it includes) is invalid. Carries every error found."""

    def __init__(self, errors: list[Diagnostic], warnings: list[Diagnostic] | None = None) -> None:
        self.errors = list(errors)
        self.warnings = list(warnings or [])
        super().__init__(self._text())

    def _text(self) -> str:
        n = len(self.errors)
        head = f"{n} error{'s' if n != 1 else ''} in tree"
        return head + ":\n" + "\n".join(f"  {d}" for d in self.errors)
