//! User configuration compiled into validated values: the evaluation and
//! training config (`eval`) and the SITL config (`sitl`). Text in, values
//! or every error at once out; reading the files is the caller's job.

pub mod eval;
pub mod network;
pub mod sitl;
