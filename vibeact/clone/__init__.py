"""The MuJoCo digital clone of the rig: scene assembly, kinematic replay and contact labelling."""
