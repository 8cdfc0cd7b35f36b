//! Action distributions and the networks that parameterise them.
