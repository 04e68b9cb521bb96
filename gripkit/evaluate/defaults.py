"""What `gripkit evaluate` runs unless told otherwise, in a module that imports nothing (for `--help`)."""

DEFAULT_OBJECTS = ("banana", "pepperoni_stick", "pringles_can", "pvc_pipe", "coffee_bean_bag")
"""The paper's five test objects, by their catalog names."""
