"""Gimbal actuator health monitor: the servo-rate residual (3.11) and its fault signatures
(3.22) from /gimbal/servo (core in :mod:`gimbal_hm.residual`, node in
:mod:`gimbal_hm.gimbal_node`)."""
