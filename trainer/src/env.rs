//! (placeholder: MuJoCo tasks, filled by the foundation work)
