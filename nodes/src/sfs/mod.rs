//! `sfs` → Z_main (paper §2.3.3, Eqs. 9–16). Work in progress.

pub mod heights;
pub mod multigrid;
pub mod split;

#[cfg(test)]
mod tests;
