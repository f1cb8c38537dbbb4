//! Shared helpers of the workspace integration tests (see `tests/`).
