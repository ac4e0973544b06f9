"""Adapters of the peers (pink, mink) to the tracking evaluation's ``Tracker`` protocol.

Each adapter builds the peer's own model from the same URDF as the robustik model, keeps only the
chain's joints (the others locked at their neutral value), maps joint vectors by name, and checks at
construction that the peer's tip pose agrees with robustik's forward kinematics, so both are scored
on the same arm.
"""
