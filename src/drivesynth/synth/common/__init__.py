"""Design pieces shared by the LQR, the MPC and the trajectory optimisation: settings, discretisation, estimation."""
