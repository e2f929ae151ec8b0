"""Robot model: Pinocchio kinematics, head camera, capsule geometry."""
