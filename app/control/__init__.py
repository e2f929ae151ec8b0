"""Whole-body control: tasks, constraints, QP back-ends and the strict-priority controllers."""
