//! What a GPU back end needs of the fast method: the CPU's plan and forward transform, so the
//! O(N_out) parts can run elsewhere.
