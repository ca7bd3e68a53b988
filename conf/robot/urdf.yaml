# Any serial arm from its URDF: robot=urdf robot.urdf=PATH robot.end_link=LINK
# Collision spheres: the URDF's <sphere> collisions, and spheres fitted to its meshes, boxes and
# cylinders (stess_torch/robot/spheres/). q_home null: the middle of the joint limits (0 for an
# unbounded joint), a pose that needs no knowledge of the arm and keeps every joint far from its limits.
name: urdf
urdf: null        # required: the URDF file
end_link: null    # required: the last link of the chain
base_link: null
tcp_offset: [0.0, 0.0, 0.0]
q_home: null
spheres_per_link: 3
max_excess: null  # m: instead of spheres_per_link, as many spheres per link as keep each within this of
                  # the link's convex hull (spheres.FitOptions; e.g. 0.005)
