fn main() {
    // SAFETY: mj_version only reads a constant from the loaded library.
    println!("host-trainer: mujoco {}", unsafe { mujoco_rs::mujoco_c::mj_version() });
}
