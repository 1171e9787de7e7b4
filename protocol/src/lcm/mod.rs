//! LCM (to be written)
