"""The harness that runs the whole simulated hand: for the tests, the benches and the demo.

- :mod:`.processes`: the simulator, the nodes (from the colcon install tree, as ``ros2 run``
  starts them) and a client node, as processes;
- :mod:`.environment`: :func:`prepare_environment`, the one call that sets up a run (DDS
  transport, a ROS domain of its own);
- :mod:`.load`: N busy processes beside a run (``--load N``, ``BRICARD_LOAD``);
- :mod:`.faults`: the fault-injection suite (a recorded stack, the scenarios by fault
  family), run by ``test/faults`` and ``bench/faults.py``.

Importing any of it changes nothing: no environment variable, no working directory.
"""

from .environment import isolate_ros_domain, prepare_environment
from .load import LOAD_ENV, CpuLoad, cpu_load, load_from_env
from .processes import (
    LAYOUTS,
    NAMESPACE,
    WS_ENV,
    Process,
    SpinThreadCalls,
    TriggerClients,
    call_service,
    executable,
    install_dir,
    layouts_arg,
    on_spin_thread,
    ros_client_node,
    sim_args,
    start_hand,
    start_node,
    start_sim,
    until_ready,
    wait_for,
    workspace_root,
)

__all__ = [
    "LAYOUTS", "LOAD_ENV", "NAMESPACE", "WS_ENV", "CpuLoad", "Process", "SpinThreadCalls",
    "TriggerClients", "call_service", "cpu_load", "executable", "install_dir",
    "isolate_ros_domain", "layouts_arg", "load_from_env", "on_spin_thread", "prepare_environment",
    "ros_client_node", "sim_args", "start_hand", "start_node", "start_sim", "until_ready",
    "wait_for", "workspace_root",
]
