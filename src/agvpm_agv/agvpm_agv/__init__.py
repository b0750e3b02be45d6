"""Synchro-drive AGV model of agvpm: parameters, inverse kinematics, inverse dynamics and a
simulated AGV behind the hardware interface (paper sections 2.3 and 3.2).

Pure numpy and the standard library; PyYAML is imported only by the YAML loaders. The ROS
driver node lives in :mod:`agvpm_agv.nodes` and is not imported here.
"""

from .dynamics import (
    AgvTorques,
    agv_inverse_dynamics,
    agv_inverse_dynamics_newton_euler,
    drive_inertia,
    holding_torque,
    newton_euler_joint_torques,
    steer_inertia,
    synchro_drive_mass_matrix,
    synchro_drive_twist_map,
)
from .kinematics import AgvMotion, SteerState, SteerTracker, agv_ik, first_motion_heading
from .params import AgvLimits, AgvParams, default_wheel_positions, load_ros_parameters
from .sim import AgvHardware, AgvState, SimulatedAgv

__all__ = [
    'AgvHardware',
    'AgvLimits',
    'AgvMotion',
    'AgvParams',
    'AgvState',
    'AgvTorques',
    'SimulatedAgv',
    'SteerState',
    'SteerTracker',
    'agv_ik',
    'agv_inverse_dynamics',
    'agv_inverse_dynamics_newton_euler',
    'default_wheel_positions',
    'drive_inertia',
    'first_motion_heading',
    'holding_torque',
    'load_ros_parameters',
    'newton_euler_joint_torques',
    'steer_inertia',
    'synchro_drive_mass_matrix',
    'synchro_drive_twist_map',
]
