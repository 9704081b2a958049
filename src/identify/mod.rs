//! Stiffness identification: the inverse of the shape map (THEORY.md section 5,
//! paper section 5.4).
