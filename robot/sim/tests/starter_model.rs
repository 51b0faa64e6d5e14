//! The starter model shipped as `household`: it loads by name from any
//! folder, is the one the demo's training makes, and recognises crops of
//! the five household objects it was not trained on.

use std::path::Path;

use homeseek_dualcam::cluster::SampleId;
use homeseek_dualcam::features::{hue_histogram, Sift, SiftParams, RECOGNITION_HUE_MASK};
use homeseek_dualcam::model::{Model, ModelLoadError};
use homeseek_dualcam::recognise::Method;
use homeseek_sim::household::{
    household_objects, photo_crops, train_on_photos, HOUSEHOLD_CROPS, OPENCV_SAMPLES,
};

#[test]
fn the_starter_model_loads_by_name_and_names_what_it_was_trained_for() {
    let model = Model::load(Path::new("household")).unwrap();
    let mut tags: Vec<&str> = model.clusters().iter().map(|c| c.tag.as_str()).collect();
    tags.sort();
    assert_eq!(tags, ["book", "cup", "keyring", "pda", "tv_remote"]);
    assert_eq!(model.samples().len(), 5 * HOUSEHOLD_CROPS);
    // Trained as the demo trains (seed 1, default parameters): same clusters.
    let kinds = household_objects(Path::new(OPENCV_SAMPLES)).unwrap();
    let (demo, _) = train_on_photos(&kinds, HOUSEHOLD_CROPS, 1, *model.params()).unwrap();
    let tags_of = |m: &Model| {
        m.clusters()
            .iter()
            .map(|c| c.tag.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(tags_of(&demo), tags_of(&model));
}

#[test]
fn the_starter_model_recognises_new_crops_of_the_household_objects() {
    let model = Model::load(Path::new("deploy/models/household.cbor")).unwrap();
    let kinds = household_objects(Path::new(OPENCV_SAMPLES)).unwrap();
    let sift = std::cell::RefCell::new(Sift::new(SiftParams::default()).unwrap());
    let crops = photo_crops(&kinds, 6, 2027).unwrap();
    let mut right = 0;
    for (tag, crop) in &crops {
        let hist = hue_histogram(crop, RECOGNITION_HUE_MASK).unwrap();
        let mut desc = None;
        let samples = model.samples();
        let mut matcher = |rep: SampleId| -> u32 {
            let Some(d) = samples
                .iter()
                .find(|s| s.id == rep)
                .and_then(|s| s.sift.as_ref())
            else {
                return 0;
            };
            let mine = desc.get_or_insert_with(|| sift.borrow_mut().describe(crop).unwrap());
            sift.borrow().match_count(mine, d).unwrap()
        };
        let rec = model
            .recognise(&hist, Method::Cascade, &mut matcher)
            .unwrap();
        right += usize::from(rec.best_tag() == Some(tag.as_str()));
    }
    assert!(
        right * 10 >= crops.len() * 8,
        "{right} of {} new crops recognised",
        crops.len()
    );
}

#[test]
fn a_model_name_that_is_not_shipped_is_refused_with_the_names_that_are() {
    let e = Model::load(Path::new("kitchen")).unwrap_err();
    assert!(matches!(e, ModelLoadError::Missing(_)), "{e:?}");
    assert!(
        e.to_string().contains("no model named `kitchen`")
            && e.to_string().contains("(shipped: household)"),
        "{e}"
    );
}
