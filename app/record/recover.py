"""`orbit-teleop recover`: a recording cut short (a killed writer, a full disk) rewritten in place with its index.

The damaged original is kept beside it: the reader may not see everything a specialised tool could still get
out of it.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from app.config.errors import ConfigError
from app.record.mcap_file import RecordingError, read_recording, rewrite


def recover_in_place(path: str | Path) -> str:
    """Rewrites `path` if it is incomplete; returns what was done. ConfigError (key FILE) when it cannot."""
    path = Path(path)
    try:
        rec = read_recording(path)
    except RecordingError as e:
        raise ConfigError("FILE", str(e)) from None
    if rec.complete:
        return f"{path}: {len(rec.steps)} steps, {len(rec.commands)} commands: complete, with its index; left as it is"
    if not rec.steps and not rec.commands:
        raise ConfigError("FILE", f"{path}: nothing readable to recover ({rec.problem}); the file is left as it is")
    backup = path.with_name(f"{path.stem}.damaged{path.suffix}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".mcap", dir=path.parent)
    os.close(fd)
    try:
        rewrite(rec, tmp)
        shutil.copymode(path, tmp)
        shutil.copy2(path, backup)
        os.replace(tmp, path)
    except OSError as e:
        raise ConfigError("FILE", f"cannot rewrite {path}: {e.strerror or e}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return (f"{path}: {len(rec.steps)} steps, {len(rec.commands)} commands recovered ({rec.problem}); rewritten with "
            f"its index, the damaged original kept as {backup}")
