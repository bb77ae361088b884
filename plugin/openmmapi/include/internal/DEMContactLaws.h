#ifndef VIBRO_OPENMM_DEM_CONTACT_LAWS_H_
#define VIBRO_OPENMM_DEM_CONTACT_LAWS_H_

/**
 * The contact laws of DEMContactForce (docs/model.md sections 3-5), written once for every
 * platform: the Reference/CPU kernels include this header as C++ (dem_real = double); the common
 * CUDA/OpenCL kernel is compiled with its text in front of src/kernels/demContact.cc, with
 * DEM_LAW_DEVICE defined and dem_real the kernel's `mixed` (plugin/platforms/common/CMakeLists.txt
 * embeds it).
 *
 * The geometry of a medium's contact with a boundary arc is here too (demArcContact, demArcRadius).
 *
 * A pair's law is evaluated in two stages, so that a kernel may keep the first per class of pairs:
 * the pair factors (demPairStiffness, demPairDamping: from E*, k_n, the damping constant, R* and
 * m*), then per contact the forces from the overlap delta, its roots and the relative velocities
 * of the contact points. The operations and their order are those of the formulas below; a kernel
 * must not regroup them (the platforms agree to rounding, the Reference platform bit for bit with
 * itself across versions).
 *
 * Units: mm, ms, g; forces N, torques N mm, energies mJ, velocities m/s (mm/ms).
 */

#ifdef DEM_LAW_DEVICE
#define DEM_LAW inline DEVICE
#else
#include <cmath>
#define DEM_LAW inline
typedef double dem_real;
#endif

// Normal laws (DEMContactForce::NormalLaw): plain Hertz, Hertz with Kuwabara-Kono or Tsuji damping,
// the linear spring-dashpot.
#define DEM_NORMAL_HERTZ 0
#define DEM_NORMAL_KUWABARA_KONO 1
#define DEM_NORMAL_TSUJI 2
#define DEM_NORMAL_LINEAR 3
// Tangential laws (DEMContactForce::TangentialLaw) and rolling resistance (RollingLaw).
#define DEM_TANGENTIAL_NONE 0
#define DEM_TANGENTIAL_COULOMB 1
#define DEM_ROLLING_NONE 0
#define DEM_ROLLING_CONSTANT 1

/**
 * Contact of a ball of radius R (mm) with a boundary arc (docs/model.md 2a): (ux, uy) = x - P_j (mm),
 * (nx, ny) the arc's unit normal at P_j into the free space, kappa its curvature (1/mm, > 0 where
 * the contour bends toward the free side), start and end its joint lines (t, h, c, s) in the arc's
 * frame (DEMContactForce::setBoundaryArc). With h = u . n, t = u . tau (tau = (-n_y, n_x)),
 * c = 1 - kappa h, s = kappa t, q = sqrt(c^2 + s^2), the gap to the circle is
 * g = (2 h - kappa (h^2 + t^2)) / (1 + q). True when the ball lies on or after the start line and
 * before the end line and 0 < g < R; then *delta = R - g (mm) and (*cnx, *cny) = (c n - s tau) / q,
 * the unit normal toward the ball.
 */
DEM_LAW bool demArcContact(dem_real ux, dem_real uy, dem_real nx, dem_real ny, dem_real kappa,
        dem_real startT, dem_real startH, dem_real startC, dem_real startS, dem_real endT,
        dem_real endH, dem_real endC, dem_real endS, dem_real radius, dem_real* delta, dem_real* cnx,
        dem_real* cny) {
    const dem_real h = ux*nx+uy*ny, t = uy*nx-ux*ny;
    const dem_real c = 1-kappa*h, s = kappa*t;
    const dem_real q = sqrt(c*c+s*s);
    const dem_real gap = (2*h-kappa*(h*h+t*t))/(1+q);
    if (!(gap > 0 && gap < radius))
        return false;
    if (!((t-startT)*startC+(h-startH)*startS >= 0 && (t-endT)*endC+(h-endH)*endS < 0))
        return false;
    *delta = radius-gap;
    *cnx = (c*nx+s*ny)/q;
    *cny = (c*ny-s*nx)/q;
    return true;
}

/**
 * Hertz radius of a ball of radius R on an arc of curvature kappa, mm: R / (1 - R kappa) with kappa
 * limited to [-1/R, 1/(2R)] (an edge sharper than the ball counts as a ball of the same size).
 */
DEM_LAW dem_real demArcRadius(dem_real radius, dem_real kappa) {
    const dem_real lo = -1/radius, hi = (dem_real) 0.5/radius;
    const dem_real k = (kappa < lo ? lo : (kappa > hi ? hi : kappa));
    return radius/(1-radius*k);
}

/** The pair's stiffness k: k1 = 4/3 E* sqrt(R*) for the Hertz laws (N/mm^1.5), k_n for linear (N/mm). */
DEM_LAW dem_real demPairStiffness(int normalLaw, dem_real eStar, dem_real kn, dem_real rstar) {
    if (normalLaw == DEM_NORMAL_LINEAR)
        return kn;
    return (dem_real) 4/(dem_real) 3*eStar*sqrt(rstar);
}

/**
 * The pair's damping factor c, such that the damping force is c u_n times sqrt(delta)
 * (Kuwabara-Kono: c = -3/2 A k1), delta^(1/4) (Tsuji: c = -alpha sqrt(m* k1)) or 1 (linear:
 * c = -2 zeta sqrt(m* k_n)); 0 for plain Hertz. ``damping`` is A (ms), alpha or zeta.
 */
DEM_LAW dem_real demPairDamping(int normalLaw, dem_real damping, dem_real k, dem_real mstar) {
    if (normalLaw == DEM_NORMAL_LINEAR)
        return -2*damping*sqrt(mstar*k);
    if (normalLaw == DEM_NORMAL_KUWABARA_KONO)
        return (dem_real) -1.5*damping*k;
    if (normalLaw == DEM_NORMAL_TSUJI)
        return -damping*sqrt(mstar*k);
    return 0;
}

/** Elastic normal force, N: k delta^(3/2) (Hertz laws; sqrtDelta = sqrt(delta)) or k delta (linear). */
DEM_LAW dem_real demElasticForce(int normalLaw, dem_real k, dem_real delta, dem_real sqrtDelta) {
    if (normalLaw == DEM_NORMAL_LINEAR)
        return k*delta;
    return k*delta*sqrtDelta;
}

/** Elastic energy of the pair, mJ: 2/5 F_el delta (Hertz laws) or k delta^2 / 2 (linear). */
DEM_LAW dem_real demElasticEnergy(int normalLaw, dem_real k, dem_real delta, dem_real elastic) {
    if (normalLaw == DEM_NORMAL_LINEAR)
        return (dem_real) 0.5*k*delta*delta;
    return (dem_real) 0.4*elastic*delta;
}

/**
 * Damping force along n, N, from the pair's damping factor c (demPairDamping), sqrt(delta),
 * delta^(1/4) (read by the Tsuji law only) and the normal relative velocity u_n (m/s, < 0 closing).
 */
DEM_LAW dem_real demDampingForce(int normalLaw, dem_real c, dem_real sqrtDelta, dem_real rootSqrtDelta,
        dem_real un) {
    if (normalLaw == DEM_NORMAL_LINEAR)
        return c*un;
    if (normalLaw == DEM_NORMAL_KUWABARA_KONO)
        return c*sqrtDelta*un;
    if (normalLaw == DEM_NORMAL_TSUJI)
        return c*rootSqrtDelta*un;
    return 0;
}

/** The normal force F_n = max(0, elastic + damping), N: a contact pushes, it never pulls. */
DEM_LAW dem_real demNormalForce(dem_real elastic, dem_real damping) {
    const dem_real f = elastic+damping;
    return (f > 0 ? f : (dem_real) 0);
}

/**
 * Tangential force along t on i, N: regularised Coulomb friction -min(mu F_n, gamma_t m* |u_t|)
 * sign(u_t) (gammaM = gamma_t m*, g/ms), or 0.
 */
DEM_LAW dem_real demTangentialForce(int tangentialLaw, dem_real mu, dem_real gammaM, dem_real fn, dem_real ut) {
    if (tangentialLaw != DEM_TANGENTIAL_COULOMB || ut == 0)
        return 0;
    const dem_real limit = mu*fn, viscous = gammaM*fabs(ut);
    const dem_real ft = (viscous < limit ? viscous : limit);
    return (ut > 0 ? -ft : ft);
}

/**
 * Rolling resistance torque on i, N mm (its opposite acts on j): -mu_r R* F_n sign(omega_i -
 * omega_j), sign(0) = 0 (rollingR = mu_r R*, mm), or 0.
 */
DEM_LAW dem_real demRollingTorque(int rollingLaw, dem_real rollingR, dem_real fn, dem_real wi, dem_real wj) {
    if (rollingLaw != DEM_ROLLING_CONSTANT || wi == wj)
        return 0;
    return rollingR*fn*(wi > wj ? (dem_real) -1 : (dem_real) 1);
}

#endif // VIBRO_OPENMM_DEM_CONTACT_LAWS_H_
