"""The ViperX 300 6DOF as a pusher: kinematics, IK, joint paths and the pusher driver."""
