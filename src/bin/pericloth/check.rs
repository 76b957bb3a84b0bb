//! `pericloth check PATH...`: per frame, the number of intersecting non-adjacent triangle pairs
//! (exact test) and the minimum non-adjacent primitive distance; fails if any frame intersects.

use std::path::PathBuf;

use pericloth::run::check::{check_frame, frame_files};

pub fn run(paths: &[PathBuf]) -> Result<(), String> {
    let files = frame_files(paths)?;
    let mut bad = 0;
    for file in &files {
        let c = check_frame(file)?;
        bad += (c.intersections > 0) as usize;
        println!(
            "{}: {} intersecting triangle pairs, min distance {:.6e}",
            file.display(),
            c.intersections,
            c.min_distance
        );
    }
    if bad > 0 {
        return Err(format!(
            "{bad} of {} frames have intersecting triangle pairs",
            files.len()
        ));
    }
    Ok(())
}
