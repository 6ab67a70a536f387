#[test]
fn crates_link() {
    let _ = map_tools::model::Reconstruction::default();
    let _ = semloc::geometry::Pose::IDENTITY;
}
