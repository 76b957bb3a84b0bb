//! A self-contained HTML viewer of an animation: one file, plain WebGL 2 written for it (no
//! library, no network), the frames embedded as base64 in a JSON script element. It plays the
//! animation with orbit/pan/zoom controls, a frame slider and play/pause; `#frame=N` in the
//! address opens it paused at frame N.

use super::animation::Animation;
use super::base64;
use serde_json::{json, Value};

/// The page; `__PERICLOTH_CORE__`, `__PERICLOTH_DATA__` and `__PERICLOTH_TITLE__` are
/// filled in.
const TEMPLATE: &str = include_str!("viewer.html");

/// The drawing code the exported viewer and the live page share (`periclothView`).
pub const VIEWER_CORE: &str = include_str!("viewer-core.js");

fn f32s<'a>(values: impl IntoIterator<Item = &'a f32>) -> String {
    let bytes: Vec<u8> = values.into_iter().flat_map(|v| v.to_le_bytes()).collect();
    base64::encode(&bytes)
}

fn u32s<'a>(values: impl IntoIterator<Item = &'a u32>) -> String {
    let bytes: Vec<u8> = values.into_iter().flat_map(|v| v.to_le_bytes()).collect();
    base64::encode(&bytes)
}

/// The data the page reads, as JSON.
pub fn data(anim: &Animation) -> Value {
    let obstacles: Vec<Value> = anim
        .obstacles
        .iter()
        .map(|o| {
            let motion = o.motion.as_ref().map(|m| {
                let flat: Vec<f32> = m
                    .iter()
                    .flat_map(|r| r.translation.into_iter().chain(r.rotation))
                    .collect();
                f32s(&flat)
            });
            let ground = (o.kind == "ground" && o.positions.len() == 4).then(|| {
                let p: Vec<glam::Vec3> = o.positions.iter().map(|q| glam::Vec3::from(*q)).collect();
                let center = (p[0] + p[1] + p[2] + p[3]) / 4.0;
                json!({
                    "center": center.to_array(),
                    "u": (p[1] - p[0]).normalize_or_zero().to_array(),
                    "v": (p[3] - p[0]).normalize_or_zero().to_array(),
                    "half": (p[1] - p[0]).length() / 2.0,
                })
            });
            json!({
                "kind": o.kind,
                "positions": f32s(o.positions.iter().flatten()),
                "normals": f32s(o.normals.iter().flatten()),
                "indices": u32s(o.triangles.iter().flatten()),
                "motion": motion,
                "ground": ground,
            })
        })
        .collect();
    let camera = anim.camera.map(|c| {
        json!({
            "eye": c.eye.to_array(),
            "target": c.target.to_array(),
            "fov": c.fov_y_degrees,
        })
    });
    json!({
        "name": anim.name,
        "frameRate": anim.frame_rate,
        "times": anim.times,
        "frames": anim.frame_indices,
        "vertexCount": anim.vertex_count(),
        "frameCount": anim.frames.len(),
        "indices": u32s(anim.triangles.iter().flatten()),
        "positions": f32s(anim.frames.iter().flatten().flatten()),
        "obstacles": obstacles,
        "camera": camera,
        "bounds": { "center": anim.bounds.center().to_array(), "radius": anim.bounds.radius() },
        "grid": anim.grid_spacing,
    })
}

/// The HTML page of `anim`.
pub fn page(anim: &Animation) -> String {
    // `</` must not appear inside a script element; `<\/` is the same JSON string
    let json = data(anim).to_string().replace("</", "<\\/");
    let title = format!("{} - pericloth", anim.name)
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    TEMPLATE
        .replacen("__PERICLOTH_CORE__", VIEWER_CORE, 1)
        .replacen("__PERICLOTH_TITLE__", &title, 1)
        .replacen("__PERICLOTH_DATA__", &json, 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::camera::Bounds;

    #[test]
    fn the_page_embeds_everything_and_loads_nothing() {
        let anim = Animation {
            name: "a</script>b".into(),
            triangles: vec![[0, 1, 2]],
            frames: vec![vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]; 2],
            frame_indices: vec![0, 1],
            times: vec![0.0, 0.1],
            frame_rate: 10.0,
            obstacles: vec![],
            camera: None,
            bounds: Bounds::of(&[glam::DVec3::ZERO, glam::DVec3::ONE]),
            grid_spacing: 0.1,
        };
        let html = page(&anim);
        assert!(!html.contains("__PERICLOTH"));
        assert!(!html.contains("a</script>b"));
        for remote in ["http://", "https://", "src=\"", "<link"] {
            assert!(!html.contains(remote), "the page references {remote}");
        }
        let start = html.find("application/json\">").unwrap() + "application/json\">".len();
        let end = start + html[start..].find("</script>").unwrap();
        let v: Value = serde_json::from_str(&html[start..end]).unwrap();
        assert_eq!(v["vertexCount"], 3);
        assert_eq!(v["frameCount"], 2);
        assert_eq!(v["name"], "a</script>b");
    }
}
