//! (placeholder: batched network engine, filled by the trainer work)
