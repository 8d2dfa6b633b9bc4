"""The simulation: the MuJoCo world (robot, table, scene), mechanisms built from their specs,
scene randomisation, rendering, and the sidecar process that steps it for the runtime."""
