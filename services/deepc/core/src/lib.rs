//! DeePC.
