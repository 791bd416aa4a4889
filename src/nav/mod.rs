//! Navigation core: Lie groups, the Right-IEKF of the paper, static self-initialisation and
//! the IMU types they share.
//!
//! Comments cite the paper's equations by their LaTeX labels (`../shared/paper/rins-w.tex`),
//! which stay put when the paper is re-typeset. The numbers they print as:
//!
//! | label | eq. | what |
//! |---|---|---|
//! | `eq:prop1`–`eq:prop3` | (1)–(3) | R, v, p propagation |
//! | `eq:gyro`, `eq:acc` | (4), (5) | IMU model: true rate + bias + noise |
//! | `eq:propend` | (7) | bias random walks (b_ω is (6)) |
//! | `eq:z` | (8) | the four motion profiles z_n |
//! | `eq:z_vel`, `eq:z_ang`, `eq:z_lat`, `eq:z_up` | (9), (10), (11), (13) | what each profile implies ((12) is the body velocity) |
//! | `eq:lstm` | (15) | the detector's LSTM |
//! | `eq:x` | (16) | the state x |
//! | — | (17)–(19) | the error e and its map to the state, χ = exp(ξ) χ̂, b = b̂ + e_b |
//! | `eq:covprop` | (20) | Riccati propagation P = F P Fᵀ + G Q Gᵀ |
//! | `eq:prop4`, `eq:prop5` | (21), (22) | stopped: v, p frozen; not rotating: R frozen |
//! | `eq:y_vel`, `eq:y_ang`, `eq:y_lat`, `eq:y_up` | (23)–(26) | the pseudo-measurements |
//! | `eq:gain`, `eq:innovation` | (27), (28) | Kalman gain, e⁺ = K (y − ŷ) |
//! | `eq:upstate`, `eq:upcov` | (29), (30) | state and covariance update |
//! | — | (31), (32) | Q and N |
//! | `bochi:eq` | (33) | χ ∈ SE_2(3) as a 5×5 matrix (Appendix A) |
//! | — | (34)–(36) | ξ, ξ^ and exp of SE_2(3) |
//! | `eq:F` | (37) | F of Appendix B; G, H^VEL, H^ANG are (38)–(40) |

pub mod iekf;
pub mod imu;
pub mod init;
pub mod lie;
pub mod still;
