"""graspmatch: data-driven whole-hand grasp synthesis (Li, Fu & Pollard 2007, and beyond)."""

__version__ = "0.1.0"
