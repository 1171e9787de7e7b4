//! Shared helpers for the integration and HIL tests.
