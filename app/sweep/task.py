"""What a Ray task runs: one resolved scenario through the headless runner of `orbit-teleop run`.

The robot model is loaded once per worker process (a worker runs many variants in turn) and kept by the
`WorkerRobots` instance that the task function closes over. Nothing is written here: worker nodes do not
share the sweep's directory, so the result goes back to the driver.
"""

from __future__ import annotations

import io
import os
import socket
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from app.config.errors import ConfigError
from app.config.scenario import Scenario


@dataclass
class WorkerRobots:
    """The robot models this worker process has loaded, by name; `loads` counts the loads (tests check it is one)."""

    models: dict = field(default_factory=dict)
    loads: int = 0

    def get(self, name: str):
        from app.model.robot_model import RobotModel

        if name not in self.models:
            self.models[name] = RobotModel.load(name)
            self.loads += 1
        return self.models[name]


def trajectory_bytes(result) -> bytes:
    """The run's `trajectory.npz`, as `orbit-teleop run` writes it."""
    buf = io.BytesIO()
    np.savez_compressed(buf, t=result.t, q=result.q, v=result.v, joint_names=np.array(result.joint_names),
                        **result.arrays)
    return buf.getvalue()


def run_variant(robots: WorkerRobots, scenario: Scenario, keep_trajectory: bool) -> dict:
    """Status `ok` with the summary, or `failed` with the error: a variant that raises does not stop the sweep."""
    from app.runner.run import ScenarioRunner

    where = {"worker": worker_info(robots)}
    started_at = time.time()
    t0 = time.perf_counter()
    try:
        robot = robots.get(scenario.robot)
        result = ScenarioRunner(scenario, robot).run()
    except ConfigError as e:
        return {"status": "failed", "error": str(e), **where}
    except Exception as e:  # a variant's crash is recorded, the sweep goes on
        tb = traceback.format_exc(limit=-3)
        return {"status": "failed", "error": f"{type(e).__name__}: {e}\n{tb}", **where}
    return {"status": "ok", "summary": result.summary,
            "trajectory": trajectory_bytes(result) if keep_trajectory else None, "worker": worker_info(robots),
            "started_at": started_at, "run_s": time.perf_counter() - t0}


def worker_info(robots: WorkerRobots) -> dict:
    """Where a variant ran: its node, process and session (a node's processes share one), and how many robot
    models that process has loaded so far."""
    import ray

    node_id = ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
    return {"node_id": node_id, "host": socket.gethostname(), "pid": os.getpid(),
            "session": os.getsid(0), "robot_loads": robots.loads}


def node_version() -> dict:
    from app.sweep.ids import code_version

    return {"version": code_version(), "host": socket.gethostname(), "pid": os.getpid()}
