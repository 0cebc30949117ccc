//! The Gymnasium MuJoCo v4 tasks, bit-exact against gymnasium 1.4.0 with mujoco 3.17.0.
