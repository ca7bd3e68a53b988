"""stess_torch: Safe-To-Explore State Spaces for policy search on robot arms.

A skill is split into prioritized tasks; a cascade of QPs turns them into joint
velocities so that lower levels (the learned movement policies) act only in the
null space of higher ones (joint limits, obstacle avoidance, projections).

Everything a user needs is here at top level::

    import stess_torch as st

    robot = st.Robot.load("yumi_right")
    scene = st.Scene(robot.name, obstacles={"plate": st.Box([0.4, -0.25, 0.23], [0.07, 0.07, 0.004])})
    h = st.TaskHierarchy(robot, [*st.safety_tasks(robot, scene.obstacles),
                                 st.Task("reach", st.PointPosition([0.46, -0.2, 0.12]), st.FirstOrder(2.0))])
    qdot = h(robot.q_home)
"""

from . import _checkout_conf  # noqa: F401  (first: a checkout's own conf/ becomes stess_torch.conf)
from .errors import (
    CheckpointError,
    ConfigError,
    InputError,
    JointLimitError,
    SafetyViolation,
    SolverError,
    StessError,
    UnknownLinkError,
    UrdfError,
)
from .geometry import Box, Cylinder, Line, Plane, Point, Sphere, axis_rotation
from .hierarchy import CascadeSolution, CascadeSolver, HierarchyStep, Level, TaskHierarchy, solve_cascade
from .learners import CEM, Exploration, GradientLearner, Learner, Outcome, PoWER, Proposal
from .policies import ContextMLPPolicy, MLPPolicy, ModulePolicy, Policy, RBFPolicy, grid_centers, plane_grid
from .robot import CollisionSphere, Kinematics, Robot
from .runs.factories import register_learner, register_policy
from .sim import BulletSim, KinematicSim, Scene, Simulator, make_sim
from .sim.scene import SceneObject
from .tasks import (
    AxisAlignment,
    AxisAlongDirection,
    AxisPointsAtLine,
    AxisRadialToLine,
    CylinderTangentCoordinates,
    FirstOrder,
    JointLimitDynamics,
    JointPositions,
    PointBetweenPlanes,
    PointCoordinates,
    PointOnCylinder,
    PointOnPlane,
    PointOutsideSphere,
    PointPosition,
    PolicyDynamics,
    SelfClearance,
    SphereClearance,
    Task,
    TaskDefinition,
    TaskDynamics,
    TaskRows,
    VelocityBounds,
    clearance_task,
    joint_limit_task,
    safety_tasks,
    self_clearance_task,
)

__version__ = "0.1.0"

__all__ = [
    # errors
    "StessError", "InputError", "ConfigError", "CheckpointError", "SolverError", "SafetyViolation",
    "UnknownLinkError", "JointLimitError", "UrdfError",
    # robot and geometry
    "Robot", "Kinematics", "CollisionSphere", "Point", "Line", "Plane", "Sphere", "Cylinder", "Box", "axis_rotation",
    # tasks
    "Task", "TaskDefinition", "TaskDynamics", "TaskRows", "AxisAlignment", "AxisAlongDirection", "AxisPointsAtLine",
    "AxisRadialToLine", "CylinderTangentCoordinates", "JointPositions", "PointBetweenPlanes", "PointCoordinates",
    "PointOnCylinder", "PointOnPlane", "PointOutsideSphere", "PointPosition", "SphereClearance", "SelfClearance",
    "self_clearance_task", "FirstOrder", "JointLimitDynamics", "PolicyDynamics", "VelocityBounds", "joint_limit_task",
    "clearance_task", "safety_tasks",
    # hierarchy
    "Level", "solve_cascade", "CascadeSolver", "CascadeSolution", "TaskHierarchy", "HierarchyStep",
    # policies and learners
    "Policy", "RBFPolicy", "MLPPolicy", "ContextMLPPolicy", "ModulePolicy", "grid_centers", "plane_grid",
    "Learner", "Proposal", "Outcome", "PoWER", "Exploration", "GradientLearner", "CEM",
    # plug-ins of the trial runner (policy.name, learner.name)
    "register_policy", "register_learner",
    # simulation
    "Scene", "SceneObject", "Simulator", "BulletSim", "KinematicSim", "make_sim",
    "__version__",
]
