"""The compiled (numba) kernel: rigid body, rotors, bumper contact and the integrator."""
