"""Offline tools that generate committed robot data (capsule models, collision pairs) from the robot's URDF."""
