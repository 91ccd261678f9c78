"""Turret simulator node: the simulated BeAMS turret alone, publishing the capture stream.

What a real turret's PIC driver would publish, simulated (``beams_sensor.simulation``): on every
ground-truth sample the capture up to it goes out on ``beams/edges`` (EDGES layout, one message
per ~20 ms of capture, stamped at its first zero reference or event, ending with the end-of-batch
marker), and nothing is decoded. A ``turret_sensor_node`` with ``source: edges`` decodes it
exactly as it decodes a real driver's stream, so a run of the default system exercises the
real-driver path; replace this node by the driver and nothing downstream changes.

Parameters: the physics, mounting and faults of ``turret_sensor_node`` in simulation (section
``/**/turret_simulator`` of ``config/turret_sensor.yaml``); the decoder's are not declared.
"""

from __future__ import annotations

from interfaces_py.runner import run_node

from .sensor_node import TurretSensorNode


class TurretSimulatorNode(TurretSensorNode):
    """The simulated turret alone: what its PIC would capture, published on ``beams/edges`` (one
    message per ~20 ms of capture, ending with the end-of-batch marker), nothing decoded. Its
    parameters are the physics, the mounting and the faults of ``TurretSensorNode`` in
    simulation; a ``turret_sensor_node`` with ``source: edges`` decodes its stream exactly as it
    decodes a real driver's."""

    NODE_NAME = 'turret_simulator'
    DECODES = False



def main(args=None) -> None:
    run_node(TurretSimulatorNode, args)


if __name__ == '__main__':
    main()
