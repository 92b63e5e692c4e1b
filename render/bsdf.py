"""Planetary regolith reflectance as a Mitsuba Python BSDF.

The lunar-Lambert model (McEwen 1991) blends Lommel-Seeliger and Lambert:

    f(i, e) = (A / pi) * [ 2 L / (mu0 + mu) + (1 - L) ]        (BRDF, sr^-1)

with ``mu0 = cos(incidence)``, ``mu = cos(emission)``, ``A`` the normal
albedo and ``L`` the limb-darkening weight. ``L = 0`` is Lambert with albedo
``A``; ``L = 1`` is Lommel-Seeliger, ``f = w / (4 pi (mu0 + mu))`` with
single-scattering albedo ``w = 8 A``. Both lobes are reciprocal.

``register()`` adds the plugin ``"lunar_lambert"`` (parameters
``reflectance``: texture, ``limb_darkening``: float). Mitsuba's ``eval``
returns BRDF x cos(theta_o); sampling is cosine-weighted (the ``direct``
integrator with a directional sun only evaluates, it never samples).
"""

from __future__ import annotations

import numpy as np

__all__ = ["register", "lunar_lambert_brdf", "PLUGIN"]

PLUGIN = "lunar_lambert"
_REGISTERED = False


def lunar_lambert_brdf(mu0, mu, *, albedo=0.25, limb_darkening=0.6):
    """Reference numpy lunar-Lambert BRDF (sr^-1); arrays broadcast.

    Parameters
    ----------
    mu0, mu : array_like
        Cosines of the incidence and emission angles (> 0).
    """
    mu0 = np.asarray(mu0, dtype=float)
    mu = np.asarray(mu, dtype=float)
    lam = float(limb_darkening)
    return albedo / np.pi * (2.0 * lam / (mu0 + mu) + (1.0 - lam))


def register() -> None:
    """Register the ``lunar_lambert`` BSDF with Mitsuba (idempotent)."""
    global _REGISTERED
    if _REGISTERED:
        return
    import drjit as dr

    from landsafe.render._mitsuba import mitsuba

    mi = mitsuba()

    class LunarLambert(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.reflectance = props.get("reflectance", None)
            if self.reflectance is None or isinstance(self.reflectance, float | int):
                value = 0.25 if self.reflectance is None else float(self.reflectance)
                self.reflectance = mi.load_dict({"type": "uniform", "value": value})
            self.limb = float(props.get("limb_darkening", 0.6))
            flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            self.m_components = [flags]
            self.m_flags = flags

        def _value(self, si, wo, active):
            mu = mi.Frame3f.cos_theta(si.wi)
            mu0 = mi.Frame3f.cos_theta(wo)
            active = active & (mu > 0.0) & (mu0 > 0.0)
            a = self.reflectance.eval_1(si, active)
            # lunar-Lambert BRDF times the foreshortening mu0
            f = a * dr.rcp(dr.pi) * (2.0 * self.limb * dr.rcp(mu0 + mu) + (1.0 - self.limb))
            return dr.select(active, f * mu0, 0.0), active

        def sample(self, ctx, si, sample1, sample2, active):
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
            bs = mi.BSDFSample3f()
            bs.wo = wo
            bs.pdf = pdf
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = mi.UInt32(0)
            value, ok = self._value(si, wo, active)
            weight = dr.select(ok & (pdf > 0.0), value / pdf, 0.0)
            return bs, mi.Spectrum(weight)

        def eval(self, ctx, si, wo, active):
            value, _ = self._value(si, wo, active)
            return mi.Spectrum(value)

        def pdf(self, ctx, si, wo, active):
            ok = (mi.Frame3f.cos_theta(si.wi) > 0.0) & (mi.Frame3f.cos_theta(wo) > 0.0)
            return dr.select(ok, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def to_string(self):
            return f"LunarLambert[limb_darkening={self.limb}]"

    mi.register_bsdf(PLUGIN, lambda props: LunarLambert(props))
    _REGISTERED = True
