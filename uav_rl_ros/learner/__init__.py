"""The DPG learner of Algorithm 1 (plain PyTorch, no ROS)."""
