"""Who drives a session: one client (a browser) holds control, the others watch, and a watcher may ask for it.

A watcher's `RequestControl` gets control at once when nobody holds it; otherwise the operator is asked. Control
then passes when the operator gives it (`GrantControl`), releases it, or leaves (`ClientGone`); an operator idle
for `idle_s` loses it too, but the session has no clock (and a replay must decide as the live session did): the
app measures the idle time and sends `GrantControl` as the local process, which is always obeyed. Every hand-over
and release brings the robot to rest first (the session's Stop), so that a new operator starts from rest.
"""

from __future__ import annotations

from app.config.errors import Refusal
from app.config.fields import check_float
from app.server import commands as cmd

IDLE_RANGE_S = (5.0, 86400.0)


class Seat:
    def __init__(self, idle_s: float):
        self.operator = ""  # the client holding control ("": nobody)
        self.request = ""  # a watcher that asked for control
        self.idle_s = idle_s

    def check(self, sender: str, what: str) -> None:
        """Raises a Refusal naming `what` unless `sender` may drive (the local process "" always may)."""
        if sender and sender != self.operator:
            raise Refusal(what, "read-only: take control first" if not self.operator
                          else "read-only: another client holds control")

    def apply(self, command, sender: str) -> tuple[str, bool] | None:
        """A control command: (what happened, whether the robot must come to rest); None for any other command."""
        handler = getattr(self, f"_on_{type(command).__name__}", None)
        return None if handler is None else handler(command, sender)

    def _on_TakeControl(self, c: cmd.TakeControl, sender: str) -> tuple[str, bool]:
        if self.operator and self.operator != sender:
            raise Refusal("Take control", "another client holds control; this one is read-only (Request control "
                                          "asks the operator)")
        self.operator = sender
        if self.request == sender:
            self.request = ""
        return "in control", False

    def _on_RequestControl(self, c: cmd.RequestControl, sender: str) -> tuple[str, bool]:
        if not sender:
            raise Refusal("Request control", "the local process is always obeyed: it needs no control")
        if sender == self.operator:
            return "in control", False
        if not self.operator:
            return self._on_TakeControl(cmd.TakeControl(), sender)
        if self.request and self.request != sender:
            raise Refusal("Request control", "another browser has already asked for control")
        self.request = sender
        return "asked the operator", False

    def _on_GrantControl(self, c: cmd.GrantControl, sender: str) -> tuple[str, bool]:
        if sender and sender != self.operator:
            raise Refusal("Give control", "only the operator can give control")
        to = c.to or self.request
        if not to:
            raise Refusal("Give control", "nobody has asked for control")
        return self._hand_over(to, c.reason or "given by the operator")

    def _on_DenyControl(self, c: cmd.DenyControl, sender: str) -> tuple[str, bool]:
        self.check(sender, "Keep control")
        asked, self.request = self.request, ""
        return (f"kept control (asked by {asked})" if asked else "nobody asked for control"), False

    def _on_ReleaseControl(self, c: cmd.ReleaseControl, sender: str) -> tuple[str, bool]:
        if not sender or sender != self.operator:
            return "not in control", False
        if self.request:
            return self._hand_over(self.request, "released by the operator")
        self.operator = ""
        return "control released", True  # nobody drives: it comes to rest

    def _on_ClientGone(self, c: cmd.ClientGone, sender: str) -> tuple[str, bool]:
        if sender and sender == self.request:
            self.request = ""
        if not sender or sender != self.operator:
            return "watcher left", False
        if self.request:
            return self._hand_over(self.request, "the operator left")
        self.operator = ""
        return "operator left", True

    def _on_SetControlIdle(self, c: cmd.SetControlIdle, sender: str) -> tuple[str, bool]:
        self.check(sender, "Control idle (s)")
        lo, hi = IDLE_RANGE_S
        self.idle_s = check_float("Control idle (s)", c.seconds, minimum=lo, maximum=hi, error=Refusal)
        return f"control passes after {self.idle_s:g} s idle", False

    def _hand_over(self, to: str, reason: str) -> tuple[str, bool]:
        self.operator, self.request = to, ""
        return f"control passed to {to} ({reason})", True
