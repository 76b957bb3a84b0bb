//! Resource limits (issue #10, item 6): a scene that cannot fit in memory is refused before
//! anything is allocated or written, naming the key, the estimate and the memory available.

mod common;
use common::{pericloth_cli, temp_dir};
use pericloth::scene::{self, resources};
use std::time::Instant;

fn run_cli(sets: &[&str], limit: Option<&str>, out: &std::path::Path) -> std::process::Output {
    let mut cmd = pericloth_cli();
    cmd.args([
        "run",
        "cloth-over-ball",
        "--quiet",
        "--frames",
        "1",
        "--out",
    ])
    .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    match limit {
        Some(l) => cmd.env(resources::MEMORY_LIMIT_VAR, l),
        None => cmd.env_remove(resources::MEMORY_LIMIT_VAR),
    };
    cmd.output().unwrap()
}

#[test]
fn a_huge_resolution_is_refused_quickly_and_writes_nothing() {
    let out = temp_dir("resources", "huge").join("out");
    let started = Instant::now();
    // 32e9 vertices: about 1e14 bytes, more than any machine this runs on
    let o = run_cli(&["membrane.mesh.resolution=[4000000000,8]"], None, &out);
    let seconds = started.elapsed().as_secs_f64();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(e.contains("membrane[0].mesh.resolution"), "{e}");
    assert!(e.contains("GB") && e.contains("available"), "{e}");
    assert!(!e.contains("panick"), "{e}");
    assert!(!out.exists(), "nothing may be written");
    assert!(seconds < 10.0, "the refusal took {seconds} s");
}

#[test]
fn the_limit_can_be_set_and_names_where_it_comes_from() {
    let dir = temp_dir("resources", "limit");
    // ci: 256 vertices (under 1 MB by the estimate); 300 × 300 × 2 layers is far above 100 MB
    let o = run_cli(
        &[
            "quality=ci",
            "membrane.mesh.resolution=[300,300]",
            "layers=2",
        ],
        Some("100M"),
        &dir.join("big"),
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("membrane[0].mesh.resolution = [300, 300] (× 2 layers)")
            && e.contains("PERICLOTH_MEMORY_LIMIT=100M"),
        "{e}"
    );
    assert!(!dir.join("big").exists());
    let o = run_cli(&["quality=ci"], Some("100M"), &dir.join("ci"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run_cli(&["quality=ci"], Some("a lot"), &dir.join("bad"));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("PERICLOTH_MEMORY_LIMIT"),
        "{e}"
    );
}

#[test]
fn vertex_counts_beyond_u32_are_refused_whatever_the_limit() {
    let dir = temp_dir("resources", "u32");
    let o = run_cli(
        &["membrane.mesh.resolution=[4000000000,8]"],
        Some("100000000T"),
        &dir.join("out"),
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("membrane[0].mesh.resolution") && e.contains("u32"),
        "{e}"
    );
    assert!(!dir.join("out").exists());
}

#[test]
fn estimates_of_the_builtin_scenes_are_modest_and_name_their_keys() {
    for name in scene::builtin::names() {
        for quality in scene::QUALITIES {
            let loaded = scene::load(name, &[format!("quality={quality}")]).unwrap();
            let e = resources::estimate(&loaded.scene, &loaded.base_dir);
            assert!(!e.items.is_empty(), "{name} {quality}");
            // the largest built-in (twisting-cylinder paper, 320K vertices) stays below 8 GB
            assert!(e.total() < 8_000_000_000, "{name} {quality}: {e:?}");
            for item in &e.items {
                assert!(
                    item.key.starts_with("membrane[") || item.key.starts_with("obstacle["),
                    "{}",
                    item.key
                );
            }
        }
    }
    // a mesh obstacle's grid follows its resolution (the mesh is read for its box)
    let loaded = scene::load("cloth-over-ball", &["quality=ci".to_string()]).unwrap();
    let mut value: toml::Value = toml::from_str(&loaded.resolved).unwrap();
    let mut spot = toml::Table::new();
    spot.insert("shape".into(), "mesh".into());
    spot.insert("mesh".into(), "builtin:spot".into());
    spot.insert("resolution".into(), 1024.into());
    value["obstacle"].as_array_mut().unwrap()[0] = toml::Value::Table(spot);
    let loaded = scene::resolve(value, "test", &[], ".".into()).unwrap();
    let e = resources::estimate(&loaded.scene, &loaded.base_dir);
    let grid = e.items.iter().find(|i| i.key == "obstacle[0].resolution");
    assert!(grid.is_some_and(|g| g.bytes > 100_000_000), "{e:?}");
}
