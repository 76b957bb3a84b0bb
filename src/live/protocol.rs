//! What the live page and the server say to each other.
//!
//! Page → server: small JSON text messages ([`ClientMessage`], at most [`MAX_MESSAGE_BYTES`]),
//! each checked by [`parse_client_message`] for size, type, fields, ranges and vertex index;
//! anything else closes the connection. Server → page: one JSON `hello` (the mesh, obstacles,
//! camera and controls, [`hello`]), JSON `notice`s, and binary frames ([`encode_frame`]).
//!
//! The binary frame (little-endian): a [`FRAME_HEADER_BYTES`]-byte header
//! `u32 magic "PCLF", u32 sequence, u32 vertices, u32 obstacles, f64 simulated time,
//! f32 steps per second, f32 force residual, u32 contact pairs, u32 flags (bit 0: playing),
//! u32 steps taken, u32 active grabs`, then `vertices × 3` f32 positions and `obstacles × 7`
//! f32 placements (translation, unit quaternion x y z w).

use crate::math::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// The largest message a page may send [bytes] (also the WebSocket frame limit).
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// `"PCLF"` as a little-endian u32.
pub const FRAME_MAGIC: u32 = u32::from_le_bytes(*b"PCLF");

/// Bytes before the positions in a binary frame.
pub const FRAME_HEADER_BYTES: usize = 48;

/// The scene keys the page may set while the simulation runs (validated as `--set` is).
pub const LIVE_KEYS: [&str; 5] = [
    "gravity_scale",
    "membrane.material.s0",
    "membrane.bending",
    "membrane.friction",
    "obstacle.friction",
];

/// A message from a page. (The variants without fields are empty structs so that
/// `deny_unknown_fields` refuses extra fields on them too.)
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ClientMessage {
    /// Run (paced to wall-clock time).
    Play {},
    /// Stop stepping.
    Pause {},
    /// One time step (while paused).
    Step {},
    /// Back to the scene's initial state.
    Reset {},
    /// A scene value for the next steps.
    Set {
        /// One of [`LIVE_KEYS`].
        key: String,
        /// A number.
        value: f64,
    },
    /// Start pulling `vertex` toward `target`.
    Grab {
        /// The vertex picked.
        vertex: u64,
        /// Where it is pulled [m].
        target: [f64; 3],
    },
    /// Move the target of this page's grab.
    Drag {
        /// The new target [m].
        target: [f64; 3],
    },
    /// Let go.
    Release {},
}

/// What the simulation applies at a step boundary (and the input log records): a page's
/// message, with the page's connection and, for a grab, the spring's stiffness.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Input {
    /// See [`ClientMessage::Play`].
    Play,
    /// See [`ClientMessage::Pause`].
    Pause,
    /// See [`ClientMessage::Step`].
    Step,
    /// See [`ClientMessage::Reset`].
    Reset,
    /// See [`ClientMessage::Set`].
    Set {
        /// The dotted scene key.
        key: String,
        /// Its value.
        value: f64,
    },
    /// See [`ClientMessage::Grab`].
    Grab {
        /// The page's connection.
        client: u64,
        /// The vertex.
        vertex: usize,
        /// The target [m].
        target: [f64; 3],
        /// The spring's stiffness [N/m].
        stiffness: f64,
    },
    /// See [`ClientMessage::Drag`].
    Drag {
        /// The page's connection.
        client: u64,
        /// The target [m].
        target: [f64; 3],
    },
    /// See [`ClientMessage::Release`] (also sent when a page's connection ends).
    Release {
        /// The page's connection.
        client: u64,
    },
}

/// What a message is checked against.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Vertices of the simulation.
    pub vertices: usize,
    /// Targets must lie within this distance of `center` [m].
    pub reach: Real,
    /// The scene's centre [m].
    pub center: Vec3,
}

/// Parses and checks one text message; the error says what is wrong.
pub fn parse_client_message(text: &str, limits: &Limits) -> Result<ClientMessage, String> {
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(format!(
            "message of {} bytes (at most {MAX_MESSAGE_BYTES})",
            text.len()
        ));
    }
    let message: ClientMessage =
        serde_json::from_str(text).map_err(|e| format!("malformed message: {e}"))?;
    let check_target = |t: &[f64; 3]| -> Result<(), String> {
        let p = Vec3::from_array(*t);
        if !p.is_finite() {
            return Err(format!("target {t:?} is not finite"));
        }
        if (p - limits.center).length() > limits.reach {
            return Err(format!(
                "target {t:?} is more than {:.3} m from the scene",
                limits.reach
            ));
        }
        Ok(())
    };
    match &message {
        ClientMessage::Set { key, value } => {
            if !LIVE_KEYS.contains(&key.as_str()) {
                return Err(format!(
                    "`{key}` cannot be set live (only {})",
                    LIVE_KEYS.join(", ")
                ));
            }
            if !value.is_finite() {
                return Err(format!("{key} = {value} is not a finite number"));
            }
        }
        ClientMessage::Grab { vertex, target } => {
            if *vertex as u128 >= limits.vertices as u128 {
                return Err(format!(
                    "vertex {vertex} is out of range (the simulation has {} vertices)",
                    limits.vertices
                ));
            }
            check_target(target)?;
        }
        ClientMessage::Drag { target } => check_target(target)?,
        _ => {}
    }
    Ok(message)
}

/// One streamed frame's header fields.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameHeader {
    /// Frames published so far, this one included.
    pub sequence: u32,
    /// Simulated time [s].
    pub time: f64,
    /// Time steps per wall-clock second, recently.
    pub steps_per_second: f32,
    /// The last step's relative force residual.
    pub force_residual: f32,
    /// Self-contact pairs of the last step.
    pub contact_pairs: u32,
    /// Whether the simulation runs.
    pub playing: bool,
    /// Time steps taken since the session started.
    pub steps: u32,
    /// Vertices pulled by a page.
    pub grabs: u32,
}

/// The binary frame of `header`, `positions` and the obstacles' `placements`
/// (translation, quaternion x y z w each).
pub fn encode_frame(header: &FrameHeader, positions: &[Vec3], placements: &[[f32; 7]]) -> Vec<u8> {
    let mut out =
        Vec::with_capacity(FRAME_HEADER_BYTES + positions.len() * 12 + placements.len() * 28);
    for v in [
        FRAME_MAGIC,
        header.sequence,
        positions.len() as u32,
        placements.len() as u32,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&header.time.to_le_bytes());
    out.extend_from_slice(&header.steps_per_second.to_le_bytes());
    out.extend_from_slice(&header.force_residual.to_le_bytes());
    for v in [
        header.contact_pairs,
        header.playing as u32,
        header.steps,
        header.grabs,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    debug_assert_eq!(out.len(), FRAME_HEADER_BYTES);
    for p in positions {
        for c in p.as_vec3().to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for q in placements.iter().flatten() {
        out.extend_from_slice(&q.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            vertices: 10,
            reach: 5.0,
            center: Vec3::ZERO,
        }
    }

    #[test]
    fn good_messages_parse() {
        let l = limits();
        assert_eq!(
            parse_client_message(r#"{"type":"pause"}"#, &l),
            Ok(ClientMessage::Pause {})
        );
        assert_eq!(
            parse_client_message(r#"{"type":"grab","vertex":9,"target":[0,1,0]}"#, &l),
            Ok(ClientMessage::Grab {
                vertex: 9,
                target: [0.0, 1.0, 0.0]
            })
        );
        assert_eq!(
            parse_client_message(r#"{"type":"set","key":"membrane.bending","value":0.1}"#, &l),
            Ok(ClientMessage::Set {
                key: "membrane.bending".into(),
                value: 0.1
            })
        );
    }

    #[test]
    fn bad_messages_are_refused_with_the_reason() {
        let l = limits();
        let long = format!(r#"{{"type":"pause","x":"{}"}}"#, "a".repeat(5000));
        let cases = [
            (
                r#"{"type":"grab","vertex":10,"target":[0,0,0]}"#,
                "out of range",
            ),
            (
                r#"{"type":"grab","vertex":-1,"target":[0,0,0]}"#,
                "malformed",
            ),
            (r#"{"type":"drag","target":[0,0]}"#, "malformed"),
            (r#"{"type":"drag","target":[0,0,0,0]}"#, "malformed"),
            (r#"{"type":"drag","target":[NaN,0,0]}"#, "malformed"),
            (r#"{"type":"drag","target":[1e400,0,0]}"#, "malformed"),
            (r#"{"type":"drag","target":[100,0,0]}"#, "from the scene"),
            (r#"{"type":"explode"}"#, "malformed"),
            (r#"{"type":"pause","extra":1}"#, "malformed"),
            (
                r#"{"type":"set","key":"solver.time_step","value":1}"#,
                "cannot be set",
            ),
            (
                r#"{"type":"set","key":"gravity_scale","value":"x"}"#,
                "malformed",
            ),
            ("not json", "malformed"),
            (&long, "bytes"),
        ];
        for (text, reason) in cases {
            let e = parse_client_message(text, &l).unwrap_err();
            assert!(e.contains(reason), "{text}: {e}");
        }
    }

    #[test]
    fn a_frame_is_its_header_then_positions_then_placements() {
        let header = FrameHeader {
            sequence: 7,
            time: 0.25,
            contact_pairs: 3,
            playing: true,
            ..Default::default()
        };
        let b = encode_frame(&header, &[Vec3::new(1.0, 2.0, 3.0)], &[[0.0; 7]]);
        assert_eq!(b.len(), FRAME_HEADER_BYTES + 12 + 28);
        assert_eq!(&b[0..4], b"PCLF");
        assert_eq!(u32::from_le_bytes(b[4..8].try_into().unwrap()), 7);
        assert_eq!(f64::from_le_bytes(b[16..24].try_into().unwrap()), 0.25);
        assert_eq!(u32::from_le_bytes(b[36..40].try_into().unwrap()), 1);
        assert_eq!(f32::from_le_bytes(b[52..56].try_into().unwrap()), 2.0);
    }
}
