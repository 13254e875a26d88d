//! Whether a device can run anything at all.

use burn::tensor::{Device, Tensor};

/// Runs one small op on `device`. burn's GPU runtimes panic when no adapter or driver is
/// found; the panic is caught (its message kept) so the caller can say so and go on.
pub fn answers(device: &Device) -> Result<(), String> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(|| {
        let t = Tensor::<1>::from_floats([1.0f32, 2.0], device);
        (t.clone() + t).into_data().try_to_vec::<f32>().ok()
    });
    std::panic::set_hook(hook);
    match result {
        Ok(Some(v)) if v == [2.0, 4.0] => Ok(()),
        Ok(other) => Err(format!("a test addition gave {other:?}")),
        Err(panic) => Err(panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend failed to start".to_string())),
    }
}
