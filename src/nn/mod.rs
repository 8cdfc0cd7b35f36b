//! The neural-network machinery: custom candle ops, dense layers, a small-matrix matmul, and
//! the actor and critic MLPs with their parameters.
//!
//! [`ops`] holds the special functions candle lacks (lnΓ, ψ, ψ′, log1p, expm1, log1mexp,
//! softplus, a fast tanh), each with its backward pass; the distributions in
//! [`crate::policy`] build on them. [`matmul`] and [`dense`] exist because candle's per-op cost,
//! not arithmetic, dominates PPO's 64-row minibatches; both multiply with [`gemm`]. [`lanes`]
//! holds branch-free f64 functions for 8 lanes at a time (the vectorised Kumaraswamy kernel);
//! [`wide`] compiles element-wise loops (activations, Adam) for AVX-512 or AVX2.
//! [`stack`] runs a whole MLP as one op.
//! [`network`] is the actor (one head per distribution parameter) and the critic. This module depends only on [`crate::rng`] (for
//! initialisation); it knows no distribution family and no environment.

pub mod dense;
pub mod gemm;
pub mod lanes;
pub mod matmul;
pub mod network;
pub mod ops;
pub mod stack;
pub mod wide;
