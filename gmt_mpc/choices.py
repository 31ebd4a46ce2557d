"""Named choices that both the scenario schema and the library accept (a leaf: imports nothing)."""

#: Discretisations of the error model (eq. 47): forward Euler, or exact zero-order hold.
DISCRETIZATIONS = ("euler", "exact")
#: Decision rules of §4.2 for when to call the QP.
RULES = ("horizon", "paper")
#: What the nmpc-fov vehicle applies when its plan is too old (nmpc.safe_input): eq. (51)'s first move, or hover.
SAFE_INPUTS = ("linear-mpc", "hover")
#: How simulate() runs the closed loop (gmt_mpc.sim.loop); "auto" picks the fastest that supports the scenario.
ENGINES = ("compiled", "python", "stepwise")
