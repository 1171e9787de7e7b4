//! moca's offline tools, beside the runtime and never under the tick: the in-process door
//! demo against the sim's world and its metrics (`moca demo`), the figures, reading LCM
//! event logs and plotting them (`moca plot`), and `moca inspect`.
pub mod demo;
pub mod inspect;
pub mod lcmlog;
pub mod plot;
pub mod plot_log;
