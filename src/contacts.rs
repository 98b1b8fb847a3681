//! Contact samples: the motor configurations at which the agent felt a touch, with what it felt,
//! in the order it felt them. What the agent side learns from; it holds no position.

use crate::motor::Posture;

/// Contact samples of an exploration, in arrival order (walk by walk, step by step).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Contacts {
    /// S, values per sensation.
    pub fields: usize,
    /// Motor configuration of each contact, rad, in [-π, π).
    pub motor: Vec<Posture>,
    /// Sensations, `fields` values per contact.
    pub sensation: Vec<f32>,
    /// Global sample index (walk · V + step) of each contact.
    pub sample_index: Vec<u64>,
}

impl Contacts {
    pub fn new(fields: usize) -> Contacts {
        Contacts { fields, ..Default::default() }
    }

    pub fn len(&self) -> usize {
        self.motor.len()
    }

    pub fn is_empty(&self) -> bool {
        self.motor.is_empty()
    }

    pub fn sensation_of(&self, i: usize) -> &[f32] {
        &self.sensation[i * self.fields..(i + 1) * self.fields]
    }

    pub fn push(&mut self, motor: Posture, sensation: &[f32], sample_index: u64) {
        self.motor.push(motor);
        self.sensation.extend_from_slice(&sensation[..self.fields]);
        self.sample_index.push(sample_index);
    }

    pub(crate) fn append(&mut self, other: &mut Contacts) {
        self.motor.append(&mut other.motor);
        self.sensation.append(&mut other.sensation);
        self.sample_index.append(&mut other.sample_index);
    }

    /// The first `n` contacts (a prefix in arrival order).
    pub fn prefix(&self, n: usize) -> Contacts {
        let n = n.min(self.len());
        Contacts {
            fields: self.fields,
            motor: self.motor[..n].to_vec(),
            sensation: self.sensation[..n * self.fields].to_vec(),
            sample_index: self.sample_index[..n].to_vec(),
        }
    }
}
