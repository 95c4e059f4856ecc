//! Reconstructions written to their final files through [`Staged`]: one photo
//! ([`Pipeline::reconstruct_to`], `densebody reconstruct`) and the batch's work per
//! photo ([`PhotoOp`], `densebody batch`, with or without `--all-people`).

use std::path::{Path, PathBuf};

use densebody_photo::Photo;

use crate::batch::{person_output, BatchItem, ItemInfo, ItemOp, PersonReport};
use crate::staging::Staged;
use crate::{
    Outcome, OutputFile, PersonChoice, Pipeline, PipelineError, ReconstructOptions, Result,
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

    /// Every person of the photo at `path`, person N's files named `<stem>.pN.<ext>`
    /// beside person 0's, whose names `files` holds (`a/b.p0.glb`, see
    /// [`all_people_outputs`]). One failing person fails the photo, so a photo's
    /// outputs are all there or none (the caller stages them together).
    pub fn reconstruct_people(
        &self,
        path: &Path,
        files: &[OutputFile],
        opts: &ReconstructOptions,
    ) -> Result<ItemInfo> {
        let photo = densebody_photo::load_photo(path, &self.limits)?;
        let Some(people) = self.people(&photo)? else {
            return Err(PipelineError::Options(
                "--all-people needs the pose model".into(),
            ));
        };
        if people.is_empty() {
            return Err(PipelineError::NoPerson {
                path: path.display().to_string(),
                reason: "the person detector found nobody".into(),
            });
        }
        let mut info = ItemInfo::default();
        for index in 0..people.len() {
            let outs: Vec<OutputFile> = files
                .iter()
                .map(|f| OutputFile {
                    write_to: person_output(&person0_to_base(&f.write_to), index),
                    name: person_output(&person0_to_base(&f.name), index),
                    format: f.format,
                })
                .collect();
            let o = self.reconstruct_person(&photo, &people, index, opts, &outs, None)?;
            if index == 0 {
                info.fit_residual_mm = Some(o.fit_residual_mm);
            }
            info.warnings.extend(
                o.warnings
                    .into_iter()
                    .map(|w| format!("person {index}: {w}")),
            );
            info.people.push(PersonReport {
                index,
                person_box: people[index].1,
                fit_residual_mm: o.fit_residual_mm,
                outputs: outs.iter().map(|f| f.name.display().to_string()).collect(),
            });
        }
        Ok(info)
    }
}

/// `--all-people`: the planned outputs become person 0's (`a/b.glb` ->
/// `a/b.p0.glb`). They are the photo's main outputs, renamed last, so they mark
/// it complete for `--resume`; the other people's are written beside them.
pub fn all_people_outputs(items: &mut [BatchItem]) {
    for item in items {
        item.outputs = item.outputs.iter().map(|o| person_output(o, 0)).collect();
    }
}

/// `a/b.p0.glb` -> `a/b.glb` (the planned person-0 name back to its base).
fn person0_to_base(p: &Path) -> PathBuf {
    let name = p.file_name().unwrap_or_default().to_string_lossy();
    match name.rsplit_once('.') {
        Some((stem, ext)) => p.with_file_name(format!(
            "{}.{ext}",
            stem.strip_suffix(".p0").unwrap_or(stem)
        )),
        None => p.to_path_buf(),
    }
}

/// The batch's work per photo on a loaded pipeline: the largest person, or with
/// `all_people` every person ([`Pipeline::reconstruct_people`]). Without a
/// pipeline (nothing was left to do, so none was loaded) every photo fails.
pub struct PhotoOp<'a> {
    pub pipeline: Option<&'a Pipeline>,
    pub export: ReconstructOptions,
    pub all_people: bool,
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
        if self.all_people {
            return pipeline.reconstruct_people(&item.input, &files, &self.export);
        }
        let outcome = pipeline.reconstruct_file(
            &item.input,
            &self.export,
            PersonChoice::Largest,
            &files,
            None,
        )?;
        Ok(ItemInfo {
            fit_residual_mm: Some(outcome.fit_residual_mm),
            warnings: outcome.warnings,
            people: Vec::new(),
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
        assert_eq!(items[0].outputs[0], PathBuf::from("out/a/b.p0.glb"));
        let base = person0_to_base(&items[0].outputs[1]);
        assert_eq!(base, PathBuf::from("out/a/b.json"));
        assert_eq!(person_output(&base, 2), PathBuf::from("out/a/b.p2.json"));
    }
}
