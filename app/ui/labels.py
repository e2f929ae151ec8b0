"""What the browser calls the modes, controllers, simulations and feature sources: display text, kept in the UI."""

MODE_LABELS = {"base_orientation": "Base orientation", "visual_servoing": "Visual servoing",
               "reorient": "Reorient (strokes)"}
CONTROLLER_LABELS = {"hierarchy": "Strict hierarchy (paper)", "placo": "PlaCo baseline"}
SIMULATION_LABELS = {"kinematic": "Kinematic", "dynamic": "Dynamic"}
FEATURE_LABELS = {"projected": "Projected", "rendered": "Rendered"}
PLANNER_LABELS = {"strokes": "Strokes (cyclic gaits)", "mpc": "MPC (plans ahead)", "none": "None (one-shot task)"}
