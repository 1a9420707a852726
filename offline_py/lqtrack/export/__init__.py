"""Formats other tools read, behind `lqtrack export` (docs/table-format.md, "Export"):
`columns` (table sections, the predicted trajectory and run logs as CSV with named columns),
`joint_trajectory` (y* in the ros2 trajectory_msgs/JointTrajectory layout, CSV and YAML)."""
