//! Zenoh plumbing.
