//! placeholder-free
