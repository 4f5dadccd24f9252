"""The simulated rig: world state, scene, sensor, firmware emulators, ground truth.

Only the CLI and the tests import this package; the product runs on a real rig without it.
"""
