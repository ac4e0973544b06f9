"""The serial-chain model: :class:`Robot`, :class:`Joint`, :class:`Mimic`; DH, URDF and MJCF constructors."""

from robustik.model.robot import Joint, JointType, Mimic, Robot

__all__ = ["Joint", "JointType", "Mimic", "Robot"]
