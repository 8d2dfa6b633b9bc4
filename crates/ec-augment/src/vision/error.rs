//! What the vision functions refuse.

/// Parameters a vision function cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    #[error("the funnel needs at least one image (--images 0 asks for none)")]
    NoImages,
    #[error("invalid {name} = {value}: {why}")]
    Invalid { name: &'static str, value: f64, why: &'static str },
    #[error("the camera does not look along the grasp's approach axis (the funnel cannot place the target in its image)")]
    CameraGeometry,
    #[error("no joint configuration reaches {what}")]
    Unreachable { what: &'static str },
}

/// `Ok` if `ok`, else [`VisionError::Invalid`].
pub(crate) fn check(ok: bool, name: &'static str, value: f64, why: &'static str) -> Result<(), VisionError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(VisionError::Invalid { name, value, why })
    }
}
