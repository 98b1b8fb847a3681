//! A change of the world asked for while the agent runs (`sm-body change KEY=VALUE`): the world
//! keys and their values as TOML text (`"arm.tool" = 50.0`), to the body, which applies it at its
//! next command batch, and to the collector, whose truth follows the body's.

use super::Envelope;
use iceoryx2::prelude::ZeroCopySend;

/// The longest text of a change, bytes.
pub const WORLD_CHANGE_TEXT: usize = 1024;

/// One change of the world: `len` bytes of `text`, UTF-8 TOML of the keys it sets.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::WorldChange")]
pub struct WorldChange {
    pub envelope: Envelope,
    pub request_id: u64,
    pub len: u32,
    pub _reserved: u32,
    pub text: [u8; WORLD_CHANGE_TEXT],
}

impl Default for WorldChange {
    fn default() -> Self {
        WorldChange { envelope: Envelope::default(), request_id: 0, len: 0, _reserved: 0, text: [0; WORLD_CHANGE_TEXT] }
    }
}

impl WorldChange {
    /// The change's text, or None when it is longer than the message or not UTF-8.
    pub fn text(&self) -> Option<&str> {
        let len = self.len as usize;
        if len > WORLD_CHANGE_TEXT {
            return None;
        }
        std::str::from_utf8(&self.text[..len]).ok()
    }

    /// Puts `text` in the message; false when it does not fit.
    pub fn set_text(&mut self, text: &str) -> bool {
        let bytes = text.as_bytes();
        if bytes.len() > WORLD_CHANGE_TEXT {
            return false;
        }
        self.text[..bytes.len()].copy_from_slice(bytes);
        self.len = bytes.len() as u32;
        true
    }
}
