//! MAVLink plumbing that does no I/O: frame codec, endpoint addresses and
//! routing. (Named `mav` so that `mavlink` keeps meaning the codec crate.)

pub mod codec;
pub mod faults;
pub mod router;
pub mod signing;
pub mod url;

pub use ::mavlink::dialects::common as msg;
