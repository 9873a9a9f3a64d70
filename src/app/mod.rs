//! The commands: clap definitions, training, evaluation and plots. The only
//! layer that knows all the others.

pub mod cli;
pub mod eval;
mod fly;
mod lab;
pub mod plot;
pub mod train;
