//! Safe binding over liblcm's C API (Debian's liblcm-dev).
