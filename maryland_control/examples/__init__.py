"""Examples of controllers from outside the rig: what a user's own node must do to drive a limb."""
