//! # pericloth
//!
//! Projective peridynamic simulation of hyperelastic membranes (Lu, Guo, He, Liu, TVCG 2023).
//! See `ARCHITECTURE.md` for the map of the code and where each equation of the paper lives.
//!
//! The nouns: a [`mesh::TriMesh`] goes in; a [`model::Model`] (static, structure of arrays) is
//! built from it; a [`model::State`] (positions, velocities) changes; [`solver::Solver::step`]
//! advances the state by one time step.

pub mod bench;
pub mod contact;
pub mod error;
pub mod export;
pub mod gpu;
pub mod io;
pub mod live;
pub mod material;
pub mod math;
pub mod mesh;
pub mod model;
pub mod render;
pub mod reproduce;
pub mod run;
pub mod scene;
pub mod solver;

pub use error::{Error, Result};
