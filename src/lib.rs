//! rilievo
