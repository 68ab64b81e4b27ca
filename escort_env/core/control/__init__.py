"""The control layer: the rigidity graph (eq. 1-2), formations and the hull test (eq. 15, 19),
the formation law's reference velocity (eq. 46b), the adaptive law (eq. 46a/46d), thruster-lag
compensation and the HOV's autopilot (eq. 46c)."""
