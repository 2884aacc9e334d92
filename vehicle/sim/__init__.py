"""Simulated PX4 quadrotor over MAVLink/UDP, for the demo and the tests."""
