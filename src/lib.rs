//! What the onav binaries (`src/bin/*.rs`) share: how they log and how they end ([`cli`]).

pub mod cli;
