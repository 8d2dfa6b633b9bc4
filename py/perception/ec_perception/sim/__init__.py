"""The simulation: the MuJoCo world (robot, table, scene), mechanisms built from their specs,
scene randomisation, rendering, and the sidecar process that steps it for the runtime.

    world.py            the robot on its table, sensors, camera; World.build(scene, seed)
    scenes.py           scene names, placement by seed, clutter, background
    mechanisms.py       build(spec, mechanism, pos, yaw); load_spec, available
      mechanism_spec.py   the spec types, reading and checking a spec file
      lock.py, drawer.py  the builders
      mechanism_parts.py  what they share: contact stiffness, Built, geometry helpers
    sidecar.py          the process (python -m ec_perception.sim.sidecar): the world's buffers and requests
      loops.py            its command loops, native (ec_runtime.SidecarLoop) and Python
      doorbell.py         the wake-up page the Python loop sleeps on
      truth.py            the mechanism's PrivilegedState and the base motion scene commands start
      detector_host.py    the grasp detector answering detect requests
    snapshot.py, bench.py  ec scene render, ec bench's Python side
"""
