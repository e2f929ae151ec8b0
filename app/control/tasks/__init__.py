"""Tasks: each unit's `rows(state, ...)` gives least-squares rows `J v ~= e_dot*` (`TaskRows`) for one level of the
hierarchy."""

from app.control.tasks.task_rows import TaskRows

__all__ = ["TaskRows"]
