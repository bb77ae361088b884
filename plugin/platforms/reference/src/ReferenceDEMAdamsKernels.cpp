#include "ReferenceDEMAdamsKernels.h"
#include "DEMContactForce.h"
#include "internal/DEMAdamsIntegratorUtilities.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/reference/ReferencePlatform.h"
#include <algorithm>
#include <cmath>
#include <istream>
#include <ostream>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

namespace {

vector<Vec3>& positionsOf(ContextImpl& context) {
    return *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData())->positions;
}

vector<Vec3>& velocitiesOf(ContextImpl& context) {
    return *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData())->velocities;
}

vector<Vec3>& forcesOf(ContextImpl& context) {
    return *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData())->forces;
}

// Adams-Bashforth weights on F_k..F_{k-3} and Adams-Moulton weights on F_{k+1}..F_{k-2}.
const double AB[4] = {55.0 / 24.0, -59.0 / 24.0, 37.0 / 24.0, -9.0 / 24.0};
const double AM[4] = {9.0 / 24.0, 19.0 / 24.0, -5.0 / 24.0, 1.0 / 24.0};
/** DOFs that PEC's fused pass corrects and then predicts while they are in the L1 cache. */
const int FusedBlock = 128;

/**
 * Save and predict the media DOFs [begin, end): the predictor pass's formulas without the kinematic
 * branch (kmask is 0 there), as a plain loop over restrict parameters that the compiler vectorises.
 * history: first put the acceleration and velocity of the current state in front of the (already
 * shifted) history a0, u0; zero: then set the forces to zero.
 */
template <bool history, bool zero>
void predictMedia(int begin, int end, double dt, double* __restrict__ x, double* __restrict__ v, double* __restrict__ f,
                  double* __restrict__ xk, double* __restrict__ vk, double* __restrict__ a0, double* __restrict__ u0,
                  const double* __restrict__ a1, const double* __restrict__ a2, const double* __restrict__ a3,
                  const double* __restrict__ u1, const double* __restrict__ u2, const double* __restrict__ u3,
                  const double* __restrict__ tmask, const double* __restrict__ mi, const double* __restrict__ gv,
                  const double* __restrict__ cd) {
    for (int d = begin; d < end; d++) {
        if (history) {
            a0[d] = (f[d] + mi[d] * (gv[d] - cd[d] * v[d])) / mi[d];
            u0[d] = v[d];
        }
        xk[d] = x[d];
        vk[d] = v[d];
        const double pu = AB[0] * u0[d] + AB[1] * u1[d] + AB[2] * u2[d] + AB[3] * u3[d];
        const double pa = AB[0] * a0[d] + AB[1] * a1[d] + AB[2] * a2[d] + AB[3] * a3[d];
        x[d] = xk[d] + dt * pu * tmask[d];
        v[d] = vk[d] + dt * pa;
        if (zero)
            f[d] = 0.0;
    }
}

/**
 * The corrector pass's formulas over the media DOFs [begin, end) (kmask 0), as a plain loop that the
 * compiler vectorises; phi is unchanged since the state was saved, so it stands for phik. zero: then
 * set the forces to zero.
 */
template <bool zero>
void correctMedia(int begin, int end, double dt, double* __restrict__ x, double* __restrict__ v, double* __restrict__ f,
                  double* __restrict__ phi, double* __restrict__ ap, double* __restrict__ up, const double* __restrict__ xk,
                  const double* __restrict__ vk, const double* __restrict__ a0, const double* __restrict__ a1,
                  const double* __restrict__ a2, const double* __restrict__ u0, const double* __restrict__ u1,
                  const double* __restrict__ u2, const double* __restrict__ tmask, const double* __restrict__ rmask,
                  const double* __restrict__ mi, const double* __restrict__ gv, const double* __restrict__ cd) {
    for (int d = begin; d < end; d++) {
        ap[d] = (f[d] + mi[d] * (gv[d] - cd[d] * v[d])) / mi[d];
        up[d] = v[d];
        const double cu = AM[0] * up[d] + AM[1] * u0[d] + AM[2] * u1[d] + AM[3] * u2[d];
        const double ca = AM[0] * ap[d] + AM[1] * a0[d] + AM[2] * a1[d] + AM[3] * a2[d];
        x[d] = xk[d] + dt * cu * tmask[d];
        phi[d] = phi[d] + dt * cu * rmask[d];
        v[d] = vk[d] + dt * ca;
        if (zero)
            f[d] = 0.0;
    }
}

} // namespace

ReferenceIntegrateDEMAdamsStepKernel::ReferenceIntegrateDEMAdamsStepKernel(string name, const Platform& platform,
                                                                           shared_ptr<DEMThreadTeam> team)
    : IntegrateDEMAdamsStepKernel(name, platform), numParticles(0), numThreads(team ? team->size() : 1), numHarmonics(0),
      numRotations(0), pec(false), moving(false), dt(0), t0(0), time(0), groups(-1), nstep(0), direct(-1),
      pendingHistory(false), pendingCorrect(false), team(team) {
}

void ReferenceIntegrateDEMAdamsStepKernel::initialize(const System& system, const DEMAdamsIntegrator& integrator) {
    numParticles = integrator.getNumParticles();
    pec = (integrator.getScheme() == DEMAdamsIntegrator::PEC);
    t0 = time = integrator.getStartTime();
    sampleParameter = integrator.getSampleTimeParameter();
    DEMAdamsIntegratorUtilities::getBodies(integrator, bodies, numHarmonics, numRotations);
    moving = (numHarmonics > 0 || numRotations > 0);
    bodyState.resize(bodies.size());
    const int n3 = 3 * numParticles;
    for (vector<double>* v : {&tmask, &rmask, &kmask, &mi, &gv, &cd, &kc, &kp, &kq, &kx, &kv, &xk, &vk, &phik, &phi, &ap, &up})
        v->assign(n3, 0.0);
    for (int k = 0; k < 4; k++) {
        a[k].assign(n3, 0.0);
        u[k].assign(n3, 0.0);
    }
    body.assign(numParticles, -1);
    isBoundary.assign(numParticles, 0);
    boundaryParticles.clear();
    double gx, gy;
    integrator.getGravity(gx, gy);
    for (int i = 0; i < numParticles; i++) {
        bool boundary;
        double rx, ry, mass, inertia, dragLinear, dragAngular;
        integrator.getParticleParameters(i, boundary, body[i], rx, ry, mass, inertia, dragLinear, dragAngular);
        double* m = &mi[3 * i];
        m[0] = m[1] = mass;
        m[2] = boundary ? mass : inertia;
        if (boundary) {
            isBoundary[i] = 1;
            boundaryParticles.push_back(i);
            const DEMAdamsIntegrator::Body& law = bodies[body[i]];
            for (int j = 0; j < 3; j++)
                kmask[3 * i + j] = 1.0;
            kc[3 * i] = law.cx;
            kc[3 * i + 1] = law.cy;
            kp[3 * i] = rx;
            kp[3 * i + 1] = ry;
            kq[3 * i] = -ry;
            kq[3 * i + 1] = rx;
            // bodies that never move: the constant position kc + kp, velocity 0
            kx[3 * i] = kc[3 * i] + kp[3 * i];
            kx[3 * i + 1] = kc[3 * i + 1] + kp[3 * i + 1];
        }
        else {
            tmask[3 * i] = tmask[3 * i + 1] = 1.0;
            rmask[3 * i + 2] = integrator.getRotation() ? 1.0 : 0.0;
            gv[3 * i] = gx;
            gv[3 * i + 1] = gy;
            cd[3 * i] = cd[3 * i + 1] = dragLinear;
            cd[3 * i + 2] = dragAngular;
        }
    }
    // runs of consecutive media: runEnd[i] is the end of the run of i
    runEnd.assign(numParticles, numParticles);
    for (int i = numParticles - 1; i >= 0; i--)
        runEnd[i] = (isBoundary[i] ? i + 1 : (i + 1 < numParticles && !isBoundary[i + 1] ? runEnd[i + 1] : i + 1));
    nstep = 0;
    direct = -1;
    pendingHistory = false;
    pendingCorrect = false;
}

void ReferenceIntegrateDEMAdamsStepKernel::parallel(const function<void(int, int)>& f) {
    if (!team) {
        f(0, numParticles);
        return;
    }
    team->run([&](int thread) {
        f((int) ((long long) numParticles * thread / numThreads), (int) ((long long) numParticles * (thread + 1) / numThreads));
    });
}

void ReferenceIntegrateDEMAdamsStepKernel::stageTime(ContextImpl& context, double ts) {
    // The CustomIntegrator's expressions, term by term (padding terms of shorter laws add exact zeros).
    for (size_t b = 0; b < bodies.size(); b++) {
        const DEMAdamsIntegrator::Body& law = bodies[b];
        BodyState& s = bodyState[b];
        double theta, omega;
        DEMAdamsIntegratorUtilities::computeRotation(law, ts, theta, omega);
        s.cosTheta = cos(theta);
        s.sinTheta = sin(theta);
        s.omega = omega;
        s.dx = s.dy = s.ux = s.uy = 0.0;
        double ramp, rampRate;
        DEMAdamsIntegratorUtilities::computeRamp(law.ramp, ts, ramp, rampRate);
        for (size_t k = 0; k < law.translation.size(); k++) {
            const DEMAdamsIntegrator::TranslationHarmonic& h = law.translation[k];
            const double sx = h.ax * sin(h.omega * ts + h.px), sy = h.ay * sin(h.omega * ts + h.py);
            const double dx = ramp * sx - h.dx0, dy = ramp * sy - h.dy0;
            const double ux = rampRate * sx + ramp * (h.ax * h.omega * cos(h.omega * ts + h.px));
            const double uy = rampRate * sy + ramp * (h.ay * h.omega * cos(h.omega * ts + h.py));
            s.dx = (k == 0 ? dx : s.dx + dx);
            s.dy = (k == 0 ? dy : s.dy + dy);
            s.ux = (k == 0 ? ux : s.ux + ux);
            s.uy = (k == 0 ? uy : s.uy + uy);
        }
        if (!law.angleParameter.empty())
            context.setParameter(law.angleParameter, theta);
    }
    if (!moving)
        return;
    for (int i : boundaryParticles) {
        const BodyState& s = bodyState[body[i]];
        for (int j = 0; j < 2; j++) {
            const int d = 3 * i + j;
            double x, v;
            if (numRotations > 0) {
                x = kc[d] + (s.cosTheta * kp[d] + s.sinTheta * kq[d]);
                v = s.omega * (s.cosTheta * kq[d] - s.sinTheta * kp[d]);
            }
            else {
                x = kc[d] + kp[d];
                v = 0.0;
            }
            if (numHarmonics > 0) {
                x += (j == 0 ? s.dx : s.dy);
                v = (numRotations > 0 ? v + (j == 0 ? s.ux : s.uy) : (j == 0 ? s.ux : s.uy));
            }
            kx[d] = x;
            kv[d] = v;
        }
        kx[3 * i + 2] = 0.0;
        kv[3 * i + 2] = (numRotations > 0 ? s.omega : 0.0);
    }
}

bool ReferenceIntegrateDEMAdamsStepKernel::directEvaluation(ContextImpl& context) {
    if (direct < 0) {
        directForces.clear();
        bool onlyContactForces = true;
        for (ForceImpl* impl : context.getForceImpls()) {
            if ((groups & (1 << impl->getOwner().getForceGroup())) == 0)
                continue;
            if (dynamic_cast<const DEMContactForce*>(&impl->getOwner()) == nullptr)
                onlyContactForces = false;
            directForces.push_back(impl);
        }
        direct = (onlyContactForces ? 1 : 0);
    }
    return direct == 1;
}

void ReferenceIntegrateDEMAdamsStepKernel::evaluate(ContextImpl& context, bool zeroed) {
    if (!directEvaluation(context)) {
        context.calcForcesAndEnergy(true, false, groups);
        return;
    }
    if (!zeroed) {
        vector<Vec3>& f = forcesOf(context);
        parallel([&](int begin, int end) { fill(f.begin() + begin, f.begin() + end, Vec3()); });
    }
    for (ForceImpl* impl : directForces)
        impl->calcForcesAndEnergy(context, true, false, groups);
}

void ReferenceIntegrateDEMAdamsStepKernel::acceleration(ContextImpl& context, vector<double>& acc, vector<double>* rate) {
    const vector<Vec3>& f = forcesOf(context);
    const vector<Vec3>& vel = velocitiesOf(context);
    parallel([&](int begin, int end) {
        for (int i = begin; i < end; i++)
            for (int j = 0; j < 3; j++) {
                const int d = 3 * i + j;
                acc[d] = (f[i][j] + mi[d] * (gv[d] - cd[d] * vel[i][j])) / mi[d];
                if (rate != NULL)
                    (*rate)[d] = vel[i][j];
            }
    });
}

void ReferenceIntegrateDEMAdamsStepKernel::pushHistory(ContextImpl& context, vector<double>* accel, vector<double>* rate) {
    // a3 = a2, a2 = a1, a1 = a0 by rotating the buffers; the old a3 becomes the new front.
    for (int k = 3; k > 0; k--) {
        a[k].swap(a[k - 1]);
        u[k].swap(u[k - 1]);
    }
    if (accel == NULL)
        acceleration(context, a[0], &u[0]);
    else {
        a[0].swap(*accel); // the scratch arrays take the old a3, u3: both are rewritten before use
        u[0].swap(*rate);
    }
}

void ReferenceIntegrateDEMAdamsStepKernel::saveState(ContextImpl& context) {
    const vector<Vec3>& pos = positionsOf(context);
    const vector<Vec3>& vel = velocitiesOf(context);
    parallel([&](int begin, int end) {
        for (int i = begin; i < end; i++)
            for (int j = 0; j < 3; j++) {
                xk[3 * i + j] = pos[i][j];
                vk[3 * i + j] = vel[i][j];
                phik[3 * i + j] = phi[3 * i + j];
            }
    });
}

void ReferenceIntegrateDEMAdamsStepKernel::startupStep(ContextImpl& context, double t) {
    vector<Vec3>& pos = positionsOf(context);
    vector<Vec3>& vel = velocitiesOf(context);
    if (!sampleParameter.empty())
        context.setParameter(sampleParameter, t);
    evaluate(context, false);
    pushHistory(context, NULL, NULL);
    saveState(context);
    stageTime(context, t + 0.5 * dt);
    parallel([&](int begin, int end) {
        for (int i = begin; i < end; i++)
            for (int j = 0; j < 3; j++) {
                const int d = 3 * i + j;
                pos[i][j] = (kmask[d] != 0 ? kx[d] : xk[d] + 0.5 * dt * vk[d] * tmask[d]);
                vel[i][j] = (kmask[d] != 0 ? kv[d] : vk[d] + 0.5 * dt * a[0][d]);
            }
    });
    evaluate(context, false);
    acceleration(context, ap, NULL);
    stageTime(context, t + 1.0 * dt);
    parallel([&](int begin, int end) {
        for (int i = begin; i < end; i++)
            for (int j = 0; j < 3; j++) {
                const int d = 3 * i + j;
                pos[i][j] = (kmask[d] != 0 ? kx[d] : xk[d] + dt * vel[i][j] * tmask[d]);
                phi[d] = phik[d] + dt * vel[i][j] * rmask[d];
                vel[i][j] = (kmask[d] != 0 ? kv[d] : vk[d] + dt * ap[d]);
            }
    });
}

void ReferenceIntegrateDEMAdamsStepKernel::adamsStep(ContextImpl& context, double t) {
    vector<Vec3>& pos = positionsOf(context);
    vector<Vec3>& vel = velocitiesOf(context);
    vector<Vec3>& f = forcesOf(context);
    const bool zero = directEvaluation(context);
    if (nstep == DEMAdamsIntegrator::NumStartupSteps) {
        // the last start-up state W_3 enters the history: its one event sample
        if (!sampleParameter.empty())
            context.setParameter(sampleParameter, t);
        evaluate(context, false);
        pushHistory(context, NULL, NULL);
    }
    // A PEC step left its corrector to this step (pendingCorrect): its boundary pseudo-particles
    // are corrected now, while kx and kv still hold the last stage time; its media are corrected in
    // the predictor pass, block by block, the corrected front (ap, up) standing in front of a0..a2
    // until the history is shifted after the pass.
    const bool correct = pendingCorrect;
    pendingCorrect = false;
    if (correct)
        for (int i : boundaryParticles)
            correctBoundary(context, i, false);
    const double ts = t + 1.0 * dt;
    stageTime(context, ts);
    // A PECE step left its history push to this step (pendingHistory): shift the history here and
    // compute (a0, u0) from the forces and velocities of the corrected state in the same pass.
    const bool history = pendingHistory;
    if (history)
        for (int k = 3; k > 0; k--) {
            a[k].swap(a[k - 1]);
            u[k].swap(u[k - 1]);
        }
    pendingHistory = false;
    double *x = &pos[0][0], *v = &vel[0][0], *force = &f[0][0];
    // the history the predictor reads: (ap, a0, a1, a2) after a deferred corrector, else a0..a3
    const int shift = (correct ? 1 : 0);
    double* ha[4] = {correct ? ap.data() : a[0].data(), a[1 - shift].data(), a[2 - shift].data(), a[3 - shift].data()};
    double* hu[4] = {correct ? up.data() : u[0].data(), u[1 - shift].data(), u[2 - shift].data(), u[3 - shift].data()};
    auto predict = (history ? (zero ? predictMedia<true, true> : predictMedia<true, false>)
                            : (zero ? predictMedia<false, true> : predictMedia<false, false>));
    // save the state and predict in one pass (each DOF is read before it is written): the media in
    // runs, the boundary pseudo-particles one by one; the forces are zeroed for a direct evaluation
    parallel([&](int begin, int end) {
        for (int i = begin; i < end;) {
            if (!isBoundary[i]) {
                const int last = min(end, runEnd[i]);
                // a deferred corrector and the predictor block by block (each block read from the L1
                // cache by the second), else the predictor alone
                const int block = (correct ? FusedBlock : 3 * (last - i));
                for (int d = 3 * i; d < 3 * last; d += block) {
                    const int e = min(3 * last, d + block);
                    if (correct)
                        correctRun(d, e, false, x, v, force);
                    predict(d, e, dt, x, v, force, xk.data(), vk.data(), ha[0], hu[0], ha[1], ha[2], ha[3], hu[1], hu[2],
                            hu[3], tmask.data(), mi.data(), gv.data(), cd.data());
                }
                i = last;
                continue;
            }
            for (int j = 0; j < 3; j++) {
                const int d = 3 * i + j;
                if (history) {
                    a[0][d] = (f[i][j] + mi[d] * (gv[d] - cd[d] * vel[i][j])) / mi[d];
                    u[0][d] = vel[i][j];
                }
                xk[d] = pos[i][j];
                vk[d] = vel[i][j];
                phik[d] = phi[d];
                const double pu = AB[0] * hu[0][d] + AB[1] * hu[1][d] + AB[2] * hu[2][d] + AB[3] * hu[3][d];
                const double pa = AB[0] * ha[0][d] + AB[1] * ha[1][d] + AB[2] * ha[2][d] + AB[3] * ha[3][d];
                pos[i][j] = (kmask[d] != 0 ? kx[d] : xk[d] + dt * pu * tmask[d]);
                vel[i][j] = (kmask[d] != 0 ? kv[d] : vk[d] + dt * pa);
            }
            if (zero)
                f[i] = Vec3();
            i++;
        }
    });
    if (correct)
        pushHistory(context, &ap, &up);
    if (pec && !sampleParameter.empty())
        context.setParameter(sampleParameter, ts);
    evaluate(context, zero);
    if (pec) {
        // the corrector goes into the next step's predictor pass, or into finishSteps()
        pendingCorrect = true;
        return;
    }
    // acceleration at the predicted state and the corrector in one pass; PECE zeroes the forces for
    // its second, direct evaluation
    correctPass(context, zero);
    if (!sampleParameter.empty())
        context.setParameter(sampleParameter, ts);
    evaluate(context, zero);
    pendingHistory = true; // pushed by the next step's predictor pass, or by finishSteps
}

void ReferenceIntegrateDEMAdamsStepKernel::correctRun(int begin, int end, bool zero, double* x, double* v, double* force) {
    auto correct = (zero ? correctMedia<true> : correctMedia<false>);
    correct(begin, end, dt, x, v, force, phi.data(), ap.data(), up.data(), xk.data(), vk.data(), a[0].data(), a[1].data(),
            a[2].data(), u[0].data(), u[1].data(), u[2].data(), tmask.data(), rmask.data(), mi.data(), gv.data(), cd.data());
}

void ReferenceIntegrateDEMAdamsStepKernel::correctBoundary(ContextImpl& context, int i, bool zero) {
    vector<Vec3>& pos = positionsOf(context);
    vector<Vec3>& vel = velocitiesOf(context);
    vector<Vec3>& f = forcesOf(context);
    for (int j = 0; j < 3; j++) {
        const int d = 3 * i + j;
        ap[d] = (f[i][j] + mi[d] * (gv[d] - cd[d] * vel[i][j])) / mi[d];
        up[d] = vel[i][j];
        const double cu = AM[0] * up[d] + AM[1] * u[0][d] + AM[2] * u[1][d] + AM[3] * u[2][d];
        const double ca = AM[0] * ap[d] + AM[1] * a[0][d] + AM[2] * a[1][d] + AM[3] * a[2][d];
        pos[i][j] = (kmask[d] != 0 ? kx[d] : xk[d] + dt * cu * tmask[d]);
        phi[d] = phik[d] + dt * cu * rmask[d];
        vel[i][j] = (kmask[d] != 0 ? kv[d] : vk[d] + dt * ca);
    }
    if (zero)
        f[i] = Vec3();
}

void ReferenceIntegrateDEMAdamsStepKernel::correctPass(ContextImpl& context, bool zero) {
    double *x = &positionsOf(context)[0][0], *v = &velocitiesOf(context)[0][0], *force = &forcesOf(context)[0][0];
    parallel([&](int begin, int end) {
        for (int i = begin; i < end;) {
            if (!isBoundary[i]) {
                const int last = min(end, runEnd[i]);
                correctRun(3 * i, 3 * last, zero, x, v, force);
                i = last;
                continue;
            }
            correctBoundary(context, i, zero);
            i++;
        }
    });
}

void ReferenceIntegrateDEMAdamsStepKernel::finishSteps(ContextImpl& context) {
    if (pendingCorrect) {
        correctPass(context, false);
        pushHistory(context, &ap, &up);
        pendingCorrect = false;
    }
    if (pendingHistory) {
        pushHistory(context, NULL, NULL);
        pendingHistory = false;
    }
}

void ReferenceIntegrateDEMAdamsStepKernel::execute(ContextImpl& context, const DEMAdamsIntegrator& integrator) {
    dt = integrator.getStepSize();
    const int newGroups = integrator.getIntegrationForceGroups();
    if (newGroups != groups)
        direct = -1; // which forces the direct evaluation calls depends on the groups
    groups = newGroups;
    if (nstep < DEMAdamsIntegrator::NumStartupSteps)
        startupStep(context, time);
    else
        adamsStep(context, time);
    nstep++;
    time = t0 + (double) nstep * dt;
    context.setStepCount(context.getStepCount() + 1);
}

double ReferenceIntegrateDEMAdamsStepKernel::computeKineticEnergy(ContextImpl& context, const DEMAdamsIntegrator& integrator) {
    const vector<Vec3>& vel = velocitiesOf(context);
    double energy = 0.0;
    for (int i = 0; i < numParticles; i++)
        for (int j = 0; j < 3; j++) {
            const int d = 3 * i + j;
            energy += 0.5 * mi[d] * vel[i][j] * vel[i][j] * (1.0 - kmask[d]);
        }
    return energy;
}

vector<double>& ReferenceIntegrateDEMAdamsStepKernel::perDof(int index) {
    return (index == 8 ? phi : (index < 4 ? a[index] : u[index - 4]));
}

void ReferenceIntegrateDEMAdamsStepKernel::getPerDofValues(ContextImpl& context, const string& name, vector<double>& values) {
    values = perDof(DEMAdamsIntegratorUtilities::getPerDofIndex(name));
}

void ReferenceIntegrateDEMAdamsStepKernel::setPerDofValues(ContextImpl& context, const string& name, const vector<double>& values) {
    perDof(DEMAdamsIntegratorUtilities::getPerDofIndex(name)) = values;
}

void ReferenceIntegrateDEMAdamsStepKernel::createCheckpoint(ContextImpl& context, ostream& stream) {
    const vector<double>* state[DEMAdamsIntegratorUtilities::NumPerDofArrays];
    for (int k = 0; k < DEMAdamsIntegratorUtilities::NumPerDofArrays; k++)
        state[k] = &perDof(k);
    DEMAdamsIntegratorUtilities::writeCheckpoint(stream, nstep, time, state);
}

void ReferenceIntegrateDEMAdamsStepKernel::loadCheckpoint(ContextImpl& context, istream& stream) {
    vector<double>* state[DEMAdamsIntegratorUtilities::NumPerDofArrays];
    for (int k = 0; k < DEMAdamsIntegratorUtilities::NumPerDofArrays; k++)
        state[k] = &perDof(k);
    DEMAdamsIntegratorUtilities::readCheckpoint(stream, nstep, time, state);
}
