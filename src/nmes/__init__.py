"""nmes: closed-loop neuromuscular electrical stimulation control.

Models, controllers and experiments of "Lyapunov-based control methods for
neuromuscular electrical stimulation" (equation numbers in docstrings refer to it),
with virtual cohorts and a safety-supervised real-time loop for real stimulators.
"""

__version__ = "0.1.0"
