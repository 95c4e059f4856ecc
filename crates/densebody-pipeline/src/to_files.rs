//! Reconstructions written to their final files through [`Staged`]: one photo
//! ([`Pipeline::reconstruct_to`], `densebody reconstruct`) and the batch's work per
//! photo ([`PhotoOp`], `densebody batch`), one person or all (`--people all`,
//! with `--scene` the scene of them all).

use std::path::{Path, PathBuf};

use densebody_photo::Photo;

use densebody_export::{Format, Scene, SceneAvatar};

use crate::batch::{person_output, BatchItem, ItemInfo, ItemOp, PersonReport};
use crate::preview::{self, group::GroupMember, Mark};
use crate::scene::{self, FittedPerson, Pinhole};
use crate::staging::Staged;
use crate::{
    export, Outcome, OutputFile, PersonChoice, Pipeline, PipelineError, ReconstructOptions, Result,
};

impl Pipeline {
    /// Reconstructs `photo` into `outputs` (final names; the format from each
    /// extension): written under temp names, moved into place when all are
    /// complete; on an error none of them is left (see [`crate::staging`]).
    pub fn reconstruct_to(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        choice: PersonChoice,
        outputs: &[PathBuf],
        preview: Option<&Path>,
    ) -> Result<Outcome> {
        let staged = Staged::prepare(outputs)?;
        let outcome = self.reconstruct(photo, opts, choice, &staged.output_files()?, preview)?;
        staged.commit()?;
        Ok(outcome)
    }

    /// [`Pipeline::reconstruct_people`] to final names: `outputs` are the base
    /// names (`avatar.glb`), person N's become `avatar.personN.glb`, the scene
    /// `avatar.scene.glb` / `.usda`; all staged together and moved into place only
    /// when every person succeeded.
    pub fn reconstruct_people_to(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        outputs: &[PathBuf],
        group: &GroupOutputs,
    ) -> Result<ItemInfo> {
        let finals: Vec<PathBuf> = outputs.iter().map(|o| person_output(o, 0)).collect();
        let staged = Staged::prepare(&finals)?;
        let info = self.reconstruct_people(photo, &staged.output_files()?, opts, group)?;
        staged.commit()?;
        Ok(info)
    }

    /// Every person of `photo` (`--people all`), person N's files named
    /// `<stem>.personN.<ext>` beside person 0's, whose names `files` holds
    /// (`a/b.person0.glb`, see [`all_people_outputs`]); with `group.scene` also
    /// the scene of them all beside them ([`scene_outputs`]), with
    /// `group.preview` the group preview. One failing person fails the photo, so
    /// a photo's outputs are all there or none (the caller stages them together:
    /// everything is written into person 0's temp folder).
    pub fn reconstruct_people(
        &self,
        photo: &Photo,
        files: &[OutputFile],
        opts: &ReconstructOptions,
        group: &GroupOutputs,
    ) -> Result<ItemInfo> {
        let path = &photo.path;
        let Some(people) = self.people(photo)? else {
            return Err(PipelineError::Options(
                "--people all needs the pose model".into(),
            ));
        };
        if people.is_empty() {
            return Err(PipelineError::NoPerson {
                path: path.display().to_string(),
                reason: "the person detector found nobody".into(),
            });
        }
        let mut info = ItemInfo::default();
        let mut done = Vec::with_capacity(people.len());
        for index in 0..people.len() {
            let outs: Vec<OutputFile> = files
                .iter()
                .map(|f| OutputFile {
                    write_to: person_output(&person0_to_base(&f.write_to), index),
                    name: person_output(&person0_to_base(&f.name), index),
                    format: f.format,
                })
                .collect();
            let o = self.reconstruct_person(photo, &people, index, opts, &outs, None)?;
            if index == 0 {
                info.fit_residual_mm = Some(o.fit_residual_mm);
            }
            info.warnings
                .extend(o.warnings.iter().map(|w| format!("person {index}: {w}")));
            info.people.push(PersonReport {
                index,
                person_box: people[index].1,
                fit_residual_mm: o.fit_residual_mm,
                outputs: outs.iter().map(|f| f.name.display().to_string()).collect(),
            });
            done.push(o);
        }
        if group.scene {
            let outs = scene_outputs(files)?;
            self.write_scene(photo, opts, &done, &outs)?;
            info.scene = outs.iter().map(|f| f.name.display().to_string()).collect();
        }
        if let Some(p) = &group.preview {
            let members: Vec<GroupMember> = done
                .iter()
                .enumerate()
                .map(|(index, o)| GroupMember {
                    index,
                    fit: &o.fit,
                    crop: o.crop,
                    landmarks: o.person.as_ref().map(preview_marks).unwrap_or_default(),
                })
                .collect();
            preview::group::write_group_preview(p, &photo.rgb, &self.model().faces, &members)?;
        }
        Ok(info)
    }

    /// Places the reconstructed people (`done`, left to right) on one floor
    /// ([`scene::place_people`]) and writes them to `outputs` (.glb and .usda).
    fn write_scene(
        &self,
        photo: &Photo,
        opts: &ReconstructOptions,
        done: &[Outcome],
        outputs: &[OutputFile],
    ) -> Result<scene::ScenePlan> {
        let (w, h) = photo.rgb.dimensions();
        let fitted: Vec<FittedPerson> = done
            .iter()
            .map(|o| FittedPerson {
                crop: o.crop,
                fit: &o.fit,
            })
            .collect();
        let plan = scene::place_people(&Pinhole::nominal(w, h), &fitted)?;
        let mut avatars = Vec::with_capacity(done.len());
        for (index, (o, place)) in done.iter().zip(&plan.people).enumerate() {
            let ctx = export::ExportContext {
                model: self.model(),
                fit: &o.fit,
                crop: o.crop,
                photo,
                opts,
                weights: self.predictor.weights_name(),
                person: o.person.as_ref(),
            };
            let (avatar, opts) = export::avatar(&ctx, format!("person{index}"))?;
            avatars.push(SceneAvatar {
                avatar,
                opts,
                placement: place.placement,
            });
        }
        let scene = Scene {
            name: format!("{}_scene", export::avatar_name(&photo.path)),
            avatars,
            camera: Some(plan.camera),
            info: serde_json::to_value(&plan)
                .map_err(|e| PipelineError::failed("the scene's record", e))?,
        };
        for o in outputs {
            let written = match o.format {
                Format::Glb => densebody_export::scene::write_scene_glb(&scene, &o.write_to),
                _ => densebody_export::scene::write_scene_usda(&scene, &o.write_to),
            };
            written.map_err(|e| {
                PipelineError::failed(format!("cannot write {}", o.name.display()), e)
            })?;
        }
        Ok(plan)
    }
}

/// The preview's marks of what the pose model saw of a person.
fn preview_marks(p: &crate::PersonInfo) -> Vec<Mark> {
    p.landmarks
        .iter()
        .zip(p.seen)
        .map(|(l, seen)| Mark {
            x: l.x,
            y: l.y,
            seen,
        })
        .collect()
}

/// What `--people all` writes besides each person's own files.
#[derive(Debug, Clone, Default)]
pub struct GroupOutputs {
    /// `--scene`: every person in one `<base>.scene.glb` and `<base>.scene.usda`.
    pub scene: bool,
    /// `--preview`: every person drawn and numbered over the photo.
    pub preview: Option<PathBuf>,
}

/// The scene files of a photo whose person-0 outputs are `files`: beside the
/// first, `a/b.person0.glb` -> `a/b.scene.glb` and `a/b.scene.usda` (written
/// into the same temp folder).
pub fn scene_outputs(files: &[OutputFile]) -> Result<Vec<OutputFile>> {
    let first = files
        .first()
        .ok_or_else(|| PipelineError::Options("--scene needs an output".into()))?;
    let named = |p: &Path, ext: &str| {
        let base = person0_to_base(p);
        let stem = base.file_stem().unwrap_or_default().to_string_lossy();
        base.with_file_name(format!("{stem}.scene.{ext}"))
    };
    ["glb", "usda"]
        .iter()
        .map(|ext| OutputFile::new(&named(&first.name, ext), &named(&first.write_to, ext)))
        .collect()
}

/// `--people all`: the planned outputs become person 0's (`a/b.glb` ->
/// `a/b.person0.glb`). They are the photo's main outputs, renamed last, so they
/// mark it complete for `--resume`; the other people's (and the scene) are
/// written beside them.
pub fn all_people_outputs(items: &mut [BatchItem]) {
    for item in items {
        item.outputs = item.outputs.iter().map(|o| person_output(o, 0)).collect();
    }
}

/// `a/b.person0.glb` -> `a/b.glb` (the planned person-0 name back to its base).
fn person0_to_base(p: &Path) -> PathBuf {
    let name = p.file_name().unwrap_or_default().to_string_lossy();
    match name.rsplit_once('.') {
        Some((stem, ext)) => p.with_file_name(format!(
            "{}.{ext}",
            stem.strip_suffix(".person0").unwrap_or(stem)
        )),
        None => p.to_path_buf(),
    }
}

/// Who a photo's avatars are of (`--people`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum People {
    /// The largest person (or, without the pose model, the network's framing).
    #[default]
    Largest,
    /// Person N from the left (`--people N`, as `--person N`).
    Index(usize),
    /// Everyone found, one avatar each (`photo.personN.glb`).
    All,
}

impl std::str::FromStr for People {
    type Err = PipelineError;
    fn from_str(s: &str) -> Result<People> {
        match s.trim().to_ascii_lowercase().as_str() {
            "largest" => Ok(People::Largest),
            "all" => Ok(People::All),
            n => n.parse().map(People::Index).map_err(|_| {
                PipelineError::Options(format!(
                    "--people {s:?}: expected largest, all or a person's index from the left (0, 1, ...)"
                ))
            }),
        }
    }
}

/// The batch's work per photo on a loaded pipeline: the largest person, person
/// N, or every person ([`Pipeline::reconstruct_people`], with the scene if
/// `group.scene`). Without a pipeline (nothing was left to do, so none was
/// loaded) every photo fails.
pub struct PhotoOp<'a> {
    pub pipeline: Option<&'a Pipeline>,
    pub export: ReconstructOptions,
    pub people: People,
    pub group: GroupOutputs,
}

impl ItemOp for PhotoOp<'_> {
    fn process(&self, item: &BatchItem, temp_outputs: &[PathBuf]) -> Result<ItemInfo> {
        let pipeline = self
            .pipeline
            .ok_or_else(|| PipelineError::Failed("internal error: pipeline not loaded".into()))?;
        let files = temp_outputs
            .iter()
            .zip(&item.outputs)
            .map(|(t, o)| OutputFile::new(o, t))
            .collect::<Result<Vec<_>>>()?;
        let choice = match self.people {
            People::All => {
                let photo = densebody_photo::load_photo(&item.input, &pipeline.limits)?;
                return pipeline.reconstruct_people(&photo, &files, &self.export, &self.group);
            }
            People::Largest => PersonChoice::Largest,
            People::Index(n) => PersonChoice::Index(n),
        };
        let outcome = pipeline.reconstruct_file(&item.input, &self.export, choice, &files, None)?;
        Ok(ItemInfo {
            fit_residual_mm: Some(outcome.fit_residual_mm),
            warnings: outcome.warnings,
            ..ItemInfo::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn person_zero_names_map_back_to_their_base() {
        let mut items = vec![BatchItem {
            input: PathBuf::from("in/a/b.jpg"),
            rel: "a/b.jpg".into(),
            outputs: vec![PathBuf::from("out/a/b.glb"), PathBuf::from("out/a/b.json")],
        }];
        all_people_outputs(&mut items);
        assert_eq!(items[0].outputs[0], PathBuf::from("out/a/b.person0.glb"));
        let base = person0_to_base(&items[0].outputs[1]);
        assert_eq!(base, PathBuf::from("out/a/b.json"));
        assert_eq!(
            person_output(&base, 2),
            PathBuf::from("out/a/b.person2.json")
        );
        let files = [OutputFile::new(
            &items[0].outputs[1],
            Path::new("t/.b.person0.tmp-1/b.person0.json"),
        )
        .unwrap()];
        let scene = scene_outputs(&files).unwrap();
        assert_eq!(scene[0].name, PathBuf::from("out/a/b.scene.glb"));
        assert_eq!(
            scene[1].write_to,
            PathBuf::from("t/.b.person0.tmp-1/b.scene.usda")
        );
        assert!(scene_outputs(&[]).is_err());
    }

    #[test]
    fn people_choices_parse() {
        assert_eq!("all".parse::<People>().unwrap(), People::All);
        assert_eq!(" Largest".parse::<People>().unwrap(), People::Largest);
        assert_eq!("2".parse::<People>().unwrap(), People::Index(2));
        for bad in ["", "-1", "everyone", "1.5"] {
            let e = bad.parse::<People>().unwrap_err().to_string();
            assert!(e.contains("expected largest, all"), "{bad}: {e}");
        }
    }
}
