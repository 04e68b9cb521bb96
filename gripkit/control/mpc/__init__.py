"""The MPC: the learned two-agent plan, its QP, its gains and its bounds."""
