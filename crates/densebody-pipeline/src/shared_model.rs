//! The body model, shared (`Arc`), with the fitting model prepared on it: the
//! prepared model borrows the body model, so the two form a self-referential pair,
//! which yoke builds without unsafe code of ours (it checks that the borrowing type
//! is covariant).

// yoke's derive implements its `Yokeable` trait with an `unsafe impl`.
#![allow(unsafe_code)]

use std::sync::Arc;

use densebody_body::BodyModel;
use densebody_fit::FitModel;
use yoke::{Yoke, Yokeable};

use crate::{PipelineError, Result};

/// [`FitModel`] in the form yoke carries.
#[derive(Yokeable)]
struct Prepared<'a>(FitModel<'a>);

/// A shared body model and its prepared fitting model.
pub(crate) struct SharedFitModel(Yoke<Prepared<'static>, Arc<BodyModel>>);

impl SharedFitModel {
    /// Prepares `model` for fitting; `Err` if its fitting rig is unusable.
    pub(crate) fn new(model: Arc<BodyModel>) -> Result<SharedFitModel> {
        Yoke::try_attach_to_cart(model, |m: &BodyModel| {
            FitModel::new(m)
                .map(Prepared)
                .map_err(|e| PipelineError::BadInput(format!("body model {}: {e}", m.name)))
        })
        .map(SharedFitModel)
    }

    pub(crate) fn model(&self) -> &BodyModel {
        self.0.backing_cart()
    }

    pub(crate) fn shared_model(&self) -> &Arc<BodyModel> {
        self.0.backing_cart()
    }

    pub(crate) fn fit_model(&self) -> &FitModel<'_> {
        &self.0.get().0
    }
}
