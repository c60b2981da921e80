"""A simulated mobile manipulator for demos and tests (standard interfaces only)."""
