"""`python -m app.tools.capsule_fit ROBOT ...`, as `orbit-teleop capsules ROBOT ...`."""

import sys

from app.tools.capsule_fit.cli import main

sys.exit(main())
