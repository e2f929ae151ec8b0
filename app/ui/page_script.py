"""A few lines of script that the panel adds to its page, for what viser's inputs do not do by themselves.

viser renders `gui.add_html` content as HTML, and an image's `onerror` attribute runs when it fails to load (the
page's own content: nothing here comes from a user). The script, installed once per page:
- commits a field of a form when it loses focus (viser's forms commit on Enter only): a typed target is sent
  when the operator presses Enter or leaves the field, never keystroke by keystroke;
- presses Stop on Escape while the focus is in a field (elsewhere viser's own hotkey does, see the panel), so
  that Escape stops the robot wherever the page has focus, without moving the 3D view;
- spaces a form's commit and a button's click at least 60 ms after the panel's last message. viser's client
  (1.1.1) sends every panel message through one 50 ms throttle that keeps only the latest, so a keystroke, the
  Enter that commits it and a click on Start within 50 ms reach the server as the click alone: the typed target
  is lost (seen on a loaded machine, where the page handles queued key events together). Stop is never held
  back; what follows it is;
- shows how many frames a second this page draws (a software-rendering browser may draw 3), and what that adds to
  the latency the status shows: an input waits for the frame being drawn, the motion for the next one (measured:
  Enter to the command at the server 640 ms at 3-4 frames a second, the server's input-to-motion 41 ms).
Without it (a viser that stops running such attributes), Enter still commits and Escape still stops outside the
fields.
"""

from __future__ import annotations

_SCRIPT = r"""
if (!window.__orbitTeleop) {
  window.__orbitTeleop = {fps: 0};
  const editable = (el) => el && (el.tagName === 'INPUT' || el.tagName === 'TEXTAREA');
  document.addEventListener('focusout', (e) => {
    const el = e.target;
    if (editable(el) && el.form && !el.disabled) el.form.requestSubmit();
  }, true);
  const GAP_MS = 60;
  let last = -1e9;
  const spaced = (el, e, again) => {
    const now = performance.now();
    if (el.__orbitDue) { el.__orbitDue = false; last = Math.max(last, now); return; }
    const at = Math.max(now, last + GAP_MS);
    last = at;
    if (at <= now) return;
    e.preventDefault(); e.stopImmediatePropagation();
    setTimeout(() => { el.__orbitDue = true; again(el); }, at - now);
  };
  document.addEventListener('input', (e) => {
    if (editable(e.target)) last = Math.max(last, performance.now());
  }, true);
  document.addEventListener('submit', (e) => spaced(e.target, e, (form) => form.requestSubmit()), true);
  document.addEventListener('click', (e) => {
    const button = e.target.closest && e.target.closest('button');
    if (!button || button.type === 'submit') return;
    if (button.textContent.trim() === 'Stop') { last = Math.max(last, performance.now()); return; }
    spaced(button, e, (b) => b.click());
  }, true);
  document.addEventListener('keydown', (e) => {
    if (e.key !== 'Escape' || !editable(e.target)) return;
    const stop = [...document.querySelectorAll('button')].find((b) => b.textContent.trim() === 'Stop');
    if (stop && !stop.disabled) { e.preventDefault(); stop.click(); }
  }, true);
  let frames = 0, since = performance.now();
  const tick = (now) => {
    frames++;
    if (now - since >= 1000) {
      window.__orbitTeleop.fps = 1000 * frames / (now - since);
      const out = document.getElementById('orbit-fps');
      if (out) out.textContent = 'this page draws ' + window.__orbitTeleop.fps.toFixed(1) + ' frames/s: it adds '
        + Math.round(2000 / Math.max(window.__orbitTeleop.fps, 0.1)) + ' ms (two frames) to Input to motion';
      frames = 0; since = now;
    }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}
"""


def page_script_html() -> str:
    """The HTML element that installs the script (and the line where it writes the frame rate)."""
    code = " ".join(line.strip() for line in _SCRIPT.strip().splitlines()).replace('"', "&quot;")
    return (f'<img src="data:," alt="" style="display:none" onerror="{code}">'
            '<div id="orbit-fps" style="font-size:0.75em;color:#868e96;padding:0 10px"></div>')
