"""Starting the simulator, the hand and client agents on the hosts of a :class:`NetBed`.

The same processes as :mod:`bricard_hand_driver.stack` starts (executables from the install
tree, the parameter file, the simulator's ports), each run inside a host's network namespace
with that host's discovery settings in its environment.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..sim.core import send_control
from ..stack import NAMESPACE, Process, executable, sim_args, workspace_root
from .namespaces import NetBed

#: Discovery settings of a host's ROS processes (ROS 2 Iron and later).
RANGES = ("SUBNET", "LOCALHOST", "OFF", "SYSTEM_DEFAULT")


@dataclass(frozen=True, slots=True)
class Discovery:
    """``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_STATIC_PEERS`` of one host."""

    automatic_range: str = "SUBNET"
    static_peers: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.automatic_range not in RANGES:
            raise ValueError(f"discovery range {self.automatic_range!r}: one of {RANGES}")

    def env(self) -> dict[str, str]:
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": self.automatic_range,
                "ROS_STATIC_PEERS": ";".join(self.static_peers)}

    def describe(self) -> str:
        peers = f" + static peers {','.join(self.static_peers)}" if self.static_peers else ""
        return f"{self.automatic_range}{peers}"


#: The deprecated switch would override the range; a host's processes never inherit it.
UNSET = ("ROS_LOCALHOST_ONLY",)


class AgentHandle:
    """A running :mod:`.agent` process and its control socket."""

    def __init__(self, host: str, process: Process, info: dict[str, Any]) -> None:
        self.host = host
        self.process = process
        self.control = info["control"]
        self.gripper_action = bool(info.get("gripper_action"))

    def __call__(self, cmd: str, **args: Any) -> Any:
        """Run agent command ``cmd``; a ``timeout`` argument bounds the agent's own wait, and
        the reply is awaited that long plus 10 s."""
        wait = float(args.get("timeout", 0.0))
        return send_control(self.control, {"cmd": cmd, **args}, timeout=wait + 10.0)


def start_sim_on(bed: NetBed, host: str, tmp: Path, *args: str) -> tuple[Process, dict[str, Any]]:
    """hardware_sim on ``host``; its ports (ptys and a control socket: files, any namespace)."""
    sim = bed.process(host, [str(executable("bricard_hand_driver", "hardware_sim")),
                             "--dir", str(tmp), *sim_args(*args)],
                      tmp / "hardware_sim.log", unset=UNSET, stdout_pipe=True)
    return sim, sim.read_json_line(timeout=60.0)


def start_hand_on(bed: NetBed, host: str, tmp: Path, ports: dict[str, Any],
                  discovery: Discovery, params: dict[str, Any] | None = None,
                  node_params: dict[str, dict[str, Any]] | None = None) -> Process:
    """``hand_node`` (driver, kinematics, grasp controller in one process) on ``host``.

    ``params`` go to every node (``-p``); ``node_params`` (by node name) go into a second
    parameter file after config/sim.yaml, since a node's entry in a file takes precedence
    over ``-p``."""
    cmd = [str(executable("bricard_hand_driver", "hand_node")), "--ros-args",
           "-r", f"__ns:={NAMESPACE}", "--params-file",
           str(workspace_root() / "config" / "sim.yaml")]
    if node_params:
        extra = tmp / f"hand_node-{host}-params.yaml"
        extra.write_text(json.dumps({f"/**/{node}": {"ros__parameters": values}
                                     for node, values in node_params.items()}))  # YAML
        cmd += ["--params-file", str(extra)]
    values = {"servo_port": ports["servo_port"], "sensor_port": ports["sensor_port"],
              **(params or {})}
    for key, value in values.items():
        cmd += ["-p", f"{key}:={value if isinstance(value, str) else json.dumps(value)}"]
    return bed.process(host, cmd, tmp / f"hand_node-{host}.log", env=discovery.env(), unset=UNSET)


def start_agent_on(bed: NetBed, host: str, tmp: Path, name: str,
                   discovery: Discovery) -> AgentHandle:
    """A client agent named ``name`` on ``host``, ready to take commands."""
    proc = bed.process(host, [sys.executable, "-m", "bricard_hand_driver.netbed.agent",
                              "--dir", str(tmp), "--name", name],
                       tmp / f"{name}.log", env=discovery.env(), unset=UNSET, stdout_pipe=True)
    return AgentHandle(host, proc, proc.read_json_line(timeout=60.0))
