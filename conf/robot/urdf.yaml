# Any serial arm from its URDF: robot=urdf robot.urdf=PATH robot.end_link=LINK
# Collision spheres: the URDF's <sphere> collisions, and spheres fitted to its meshes (STL, OBJ, DAE),
# boxes and cylinders (stess_torch/robot/spheres/). q_home null: the reach experiments choose a start
# for the arm (stess_torch/experiments/start.py: collision-free, away from the joint limits, the end
# effector where the experiment's geometry is placed); elsewhere the middle of the joint limits.
name: urdf
urdf: null        # required: the URDF file
end_link: null    # required: the last link of the chain
base_link: null
tcp_offset: [0.0, 0.0, 0.0]  # the TCP in end_link's frame (m): the end link's origin unless given
q_home: null      # [n numbers] in joint order: the start of every experiment
package_dirs: []  # folders package://PKG/... mesh URIs are found in (a folder named PKG, or one holding PKG),
                  # besides the URDF's ancestors and ROS_PACKAGE_PATH
spheres_per_link: 3
max_excess: null  # m: instead of spheres_per_link, as many spheres per link as keep each within this of
                  # the link's convex hull (spheres.FitOptions; e.g. 0.005)
