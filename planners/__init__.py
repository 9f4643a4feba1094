"""Model-based steering controllers (imported as ``hybrid_drive.planners``).

CasADi nonlinear MPC, OSQP linear MPC, LQR and the DeepDriving rule, all tracking the target
lateral offset D_o of the cognitive map, registered in :mod:`hybrid_drive.registry`.
"""
