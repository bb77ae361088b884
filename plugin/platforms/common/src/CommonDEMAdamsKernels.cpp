#include "CommonDEMAdamsKernels.h"
#include "CommonDEMKernelSources.h"
#include "CommonEnvironment.h"
#include "DEMContactForce.h"
#include "internal/DEMAdamsIntegratorUtilities.h"
#include "openmm/OpenMMException.h"
#include "openmm/common/ContextSelector.h"
#include "openmm/internal/ContextImpl.h"
#include <algorithm>
#include <cmath>
#include <istream>
#include <map>
#include <ostream>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

namespace {

// Adams-Bashforth weights on F_k..F_{k-3} and Adams-Moulton weights on F_{k+1}..F_{k-2}.
const double AB[4] = {55.0 / 24.0, -59.0 / 24.0, 37.0 / 24.0, -9.0 / 24.0};
const double AM[4] = {9.0 / 24.0, 19.0 / 24.0, -5.0 / 24.0, 1.0 / 24.0};

} // namespace

/**
 * Permutes every per-atom array (history, phi, the saved state a pending PEC corrector reads, the
 * constants) into the new atom order, on the device: only the map of old indices is uploaded.
 */
class CommonIntegrateDEMAdamsStepKernel::ReorderListener : public ComputeContext::ReorderListener {
public:
    explicit ReorderListener(CommonIntegrateDEMAdamsStepKernel& owner) : owner(owner) {
    }
    void execute() {
        owner.permuteToAtomOrder();
    }
private:
    CommonIntegrateDEMAdamsStepKernel& owner;
};

CommonIntegrateDEMAdamsStepKernel::CommonIntegrateDEMAdamsStepKernel(string name, const Platform& platform, ComputeContext& cc)
    : IntegrateDEMAdamsStepKernel(name, platform), cc(cc), pec(false), rotation(true), useDouble(false), pendingPush(false), pendingCorrect(false),
      numParticles(0), numHarmonics(0), numRotations(0), lawStride(0), groups(-1), head(0), dt(0), t0(0), time(0),
      gravityX(0), gravityY(0), nstep(0), sortInterval(0), stepsSinceSort(0) {
}

void CommonIntegrateDEMAdamsStepKernel::initialize(const System& system, const DEMAdamsIntegrator& integrator) {
    cc.initializeContexts(); // the atom arrays and order exist from here on (as for OpenMM's integrators)
    ContextSelector selector(cc);
    numParticles = integrator.getNumParticles();
    pec = (integrator.getScheme() == DEMAdamsIntegrator::PEC);
    t0 = time = integrator.getStartTime();
    sampleParameter = integrator.getSampleTimeParameter();
    useDouble = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
    integrator.getGravity(gravityX, gravityY);
    rotation = integrator.getRotation();
    DEMAdamsIntegratorUtilities::getBodies(integrator, bodies, numHarmonics, numRotations);
    lawStride = 7 * numHarmonics + 4 * numRotations + 1; // the harmonics, then the body's ramp (ms)
    dofData.resize(numParticles);
    kinData.resize(numParticles);
    bodyData.resize(numParticles);
    for (int i = 0; i < numParticles; i++) {
        bool boundary;
        double rx, ry, mass, inertia, dragLinear, dragAngular;
        integrator.getParticleParameters(i, boundary, bodyData[i], rx, ry, mass, inertia, dragLinear, dragAngular);
        if (boundary) {
            const DEMAdamsIntegrator::Body& law = bodies[bodyData[i]];
            dofData[i] = mm_double4(mass, mass, 0.0, 0.0);
            kinData[i] = mm_double4(rx, ry, law.cx, law.cy);
        }
        else {
            bodyData[i] = -1;
            dofData[i] = mm_double4(mass, inertia, dragLinear, dragAngular);
            kinData[i] = mm_double4(0.0, 0.0, 0.0, 0.0);
        }
    }

    const int padded = cc.getPaddedNumAtoms();
    const int mixed4Size = 4 * (useDouble ? sizeof(double) : sizeof(float));
    const int lawSize = (cc.getSupportsDoublePrecision() ? sizeof(double) : sizeof(float));
    dofInfo.initialize(cc, padded, mixed4Size, "demAdamsDofInfo");
    kinInfo.initialize(cc, padded, mixed4Size, "demAdamsKinInfo");
    bodyOf.initialize<int>(cc, padded, "demAdamsBody");
    laws.initialize(cc, max(1, (int) bodies.size() * lawStride), lawSize, "demAdamsLaws");
    lawCounts.initialize<mm_int2>(cc, max((size_t) 1, bodies.size()), "demAdamsLawCounts");
    history.initialize(cc, 12 * padded, mixed4Size / 2, "demAdamsHistory"); // 4 slots of 3 mixed2 rows
    phi.initialize(cc, padded, mixed4Size / 4, "demAdamsPhi"); // the z angle; x, y in phiXY
    xk.initialize(cc, padded, mixed4Size, "demAdamsXk");
    vk.initialize(cc, padded, mixed4Size, "demAdamsVk");
    scratch.initialize(cc, 6 * padded, mixed4Size, "demAdamsScratch"); // the size of the history
    scratchInt.initialize<int>(cc, padded, "demAdamsScratchInt");
    permuteMap.initialize<int>(cc, padded, "demAdamsPermuteMap");

    vector<double> table(laws.getSize(), 0.0);
    vector<mm_int2> counts(lawCounts.getSize(), mm_int2(0, 0));
    for (size_t b = 0; b < bodies.size(); b++) {
        double* law = &table[b * lawStride];
        for (size_t k = 0; k < bodies[b].translation.size(); k++) {
            const DEMAdamsIntegrator::TranslationHarmonic& h = bodies[b].translation[k];
            const double values[7] = {h.ax, h.ay, h.omega, h.px, h.py, h.dx0, h.dy0};
            copy(values, values + 7, law + 7 * k);
        }
        for (size_t r = 0; r < bodies[b].rotation.size(); r++) {
            const DEMAdamsIntegrator::RotationHarmonic& h = bodies[b].rotation[r];
            const double values[4] = {h.amplitude, h.omega, h.phase, h.theta0};
            copy(values, values + 4, law + 7 * numHarmonics + 4 * r);
        }
        law[7 * numHarmonics + 4 * numRotations] = bodies[b].ramp;
        counts[b] = mm_int2((int) bodies[b].translation.size(), (int) bodies[b].rotation.size());
    }
    if (cc.getSupportsDoublePrecision())
        laws.upload(table);
    else {
        vector<float> single(table.begin(), table.end());
        laws.upload(single);
    }
    lawCounts.upload(counts);
    lastOrder = cc.getAtomIndex();
    uploadParticleData();
    vector<vector<double> > zero(DEMAdamsIntegratorUtilities::NumPerDofArrays, vector<double>(3 * numParticles, 0.0));
    uploadState(lastOrder, zero);
    nstep = 0;
    sortInterval = integerFromEnvironment("DEMAdamsIntegrator", "VIBRO_DEM_SORT_INTERVAL", 0, 1 << 30,
                                          DefaultSortInterval, "every " + to_string(DefaultSortInterval) + " steps");
    // Only the DEM contact force follows any permutation of the atoms (OpenMM's other forces keep
    // per-atom data that only OpenMM's own reordering, among identical particles, respects).
    bool onlyContactForces = (system.getNumConstraints() == 0);
    for (int i = 0; i < system.getNumForces(); i++)
        onlyContactForces = onlyContactForces && dynamic_cast<const DEMContactForce*>(&system.getForce(i)) != NULL;
    for (int i = 0; i < system.getNumParticles(); i++)
        onlyContactForces = onlyContactForces && !system.isVirtualSite(i);
    if (!onlyContactForces)
        sortInterval = 0;
    createKernels();
    cc.addReorderListener(new ReorderListener(*this));
}

void CommonIntegrateDEMAdamsStepKernel::permuteToAtomOrder() {
    const vector<int>& order = cc.getAtomIndex();
    if (numParticles == 0)
        return;
    vector<int> oldIndex(numParticles), map(cc.getPaddedNumAtoms(), 0);
    for (int s = 0; s < numParticles; s++)
        oldIndex[lastOrder[s]] = s;
    for (int s = 0; s < numParticles; s++)
        map[s] = oldIndex[order[s]];
    permuteMap.upload(map);
    gather2Kernel->execute(12 * numParticles);
    copyBack2Kernel->execute(12 * numParticles);
    gather1Kernel->execute(numParticles);
    copyBack1Kernel->execute(numParticles);
    for (ComputeArray* array : {&xk, &vk, &dofInfo, &kinInfo}) {
        gatherKernel->setArg(0, *array);
        gatherKernel->execute(numParticles);
        copyBackKernel->setArg(1, *array);
        copyBackKernel->execute(numParticles);
    }
    gatherIntKernel->execute(numParticles);
    copyBackIntKernel->execute(numParticles);
    lastOrder = order;
}

void CommonIntegrateDEMAdamsStepKernel::uploadParticleData() {
    const int padded = cc.getPaddedNumAtoms();
    vector<mm_double4> dof(padded, mm_double4(1.0, 1.0, 0.0, 0.0)), kin(padded, mm_double4(0.0, 0.0, 0.0, 0.0));
    vector<int> body(padded, -1);
    for (int s = 0; s < numParticles; s++) {
        const int i = lastOrder[s];
        dof[s] = dofData[i];
        kin[s] = kinData[i];
        body[s] = bodyData[i];
    }
    dofInfo.upload(dof, true);
    kinInfo.upload(kin, true);
    bodyOf.upload(body);
}

void CommonIntegrateDEMAdamsStepKernel::downloadState(const vector<int>& order, vector<vector<double> >& state) {
    const int padded = cc.getPaddedNumAtoms();
    vector<mm_double2> h;
    vector<double> p;
    history.download(h, true);
    phi.download(p, true);
    state.assign(DEMAdamsIntegratorUtilities::NumPerDofArrays, vector<double>(3 * numParticles, 0.0));
    for (int k = 0; k < 4; k++) {
        // a_k and u_k are in ring slot (head + k) mod 4: rows (ax, ay), (az, ux), (uy, uz)
        const mm_double2* row = h.data() + 3 * padded * ((head + k) & 3);
        for (int s = 0; s < numParticles; s++) {
            double* a = &state[k][3 * order[s]];
            double* u = &state[4 + k][3 * order[s]];
            a[0] = row[s].x;
            a[1] = row[s].y;
            a[2] = row[padded + s].x;
            u[0] = row[padded + s].y;
            u[1] = row[2 * padded + s].x;
            u[2] = row[2 * padded + s].y;
        }
    }
    for (int i = 0; i < numParticles; i++) {
        state[8][3 * i] = phiXY[2 * i];
        state[8][3 * i + 1] = phiXY[2 * i + 1];
    }
    for (int s = 0; s < numParticles; s++)
        state[8][3 * order[s] + 2] = p[s];
}

void CommonIntegrateDEMAdamsStepKernel::uploadState(const vector<int>& order, const vector<vector<double> >& state) {
    const int padded = cc.getPaddedNumAtoms();
    vector<mm_double2> h(12 * padded, mm_double2(0, 0));
    vector<double> p(padded, 0.0);
    for (int k = 0; k < 4; k++) {
        mm_double2* row = h.data() + 3 * padded * k;
        for (int s = 0; s < numParticles; s++) {
            const double* a = &state[k][3 * order[s]];
            const double* u = &state[4 + k][3 * order[s]];
            row[s] = mm_double2(a[0], a[1]);
            row[padded + s] = mm_double2(a[2], u[0]);
            row[2 * padded + s] = mm_double2(u[1], u[2]);
        }
    }
    phiXY.resize(2 * numParticles);
    for (int i = 0; i < numParticles; i++) {
        phiXY[2 * i] = state[8][3 * i];
        phiXY[2 * i + 1] = state[8][3 * i + 1];
    }
    for (int s = 0; s < numParticles; s++)
        p[s] = state[8][3 * order[s] + 2];
    head = 0;
    history.upload(h, true);
    phi.upload(p, true);
}

void CommonIntegrateDEMAdamsStepKernel::createKernels() {
    map<string, string> defines;
    defines["NUM_ATOMS"] = cc.intToString(numParticles);
    defines["PADDED_NUM_ATOMS"] = cc.intToString(cc.getPaddedNumAtoms());
    defines["NUM_HARMONICS"] = cc.intToString(numHarmonics);
    defines["NUM_ROTATIONS"] = cc.intToString(numRotations);
    defines["LAW_STRIDE"] = cc.intToString(lawStride);
    defines["RMASK"] = (rotation ? "1" : "0");
    for (int k = 0; k < 4; k++) {
        defines["AB" + cc.intToString(k)] = "((mixed) " + cc.doubleToString(AB[k], true) + ")";
        defines["AM" + cc.intToString(k)] = "((mixed) " + cc.doubleToString(AM[k], true) + ")";
    }
    if (cc.getUseMixedPrecision())
        defines["USE_MIXED_PRECISION"] = "1";
    ComputeProgram program = cc.compileProgram(CommonDEMKernelSources::demAdams, defines);
    halfKernel = program->createKernel("adamsStartupHalf");
    fullKernel = program->createKernel("adamsStartupFull");
    predictKernel = program->createKernel("adamsPredict");
    correctKernel = program->createKernel("adamsCorrect");
    gatherKernel = program->createKernel("adamsGather");
    copyBackKernel = program->createKernel("adamsCopyBack");
    gather2Kernel = program->createKernel("adamsGather2");
    copyBack2Kernel = program->createKernel("adamsCopyBack2");
    gather1Kernel = program->createKernel("adamsGather1");
    copyBack1Kernel = program->createKernel("adamsCopyBack1");
    gatherIntKernel = program->createKernel("adamsGatherInt");
    copyBackIntKernel = program->createKernel("adamsCopyBackInt");
    ArrayInterface& posq = cc.getPosq();
    ArrayInterface& correction = (cc.getUseMixedPrecision() ? cc.getPosqCorrection() : cc.getPosq());
    ArrayInterface& velm = cc.getVelm();
    ArrayInterface& force = cc.getLongForceBuffer();

    // half step and predictor: the same arguments
    for (ComputeKernel* kernel : {&halfKernel, &predictKernel}) {
        (*kernel)->addArg(posq);
        (*kernel)->addArg(correction);
        (*kernel)->addArg(velm);
        (*kernel)->addArg(xk);
        (*kernel)->addArg(vk);
        (*kernel)->addArg(history);
        (*kernel)->addArg(); // 6: head
        (*kernel)->addArg(); // 7: dt
        (*kernel)->addArg(); // 8: ts
        (*kernel)->addArg(kinInfo);
        (*kernel)->addArg(bodyOf);
        (*kernel)->addArg(laws);
        (*kernel)->addArg(lawCounts);
        (*kernel)->addArg(force);
        (*kernel)->addArg(dofInfo);
        addMixedArg(*kernel, gravityX);
        addMixedArg(*kernel, gravityY);
    }
    predictKernel->addArg(); // 17: push
    predictKernel->addArg(phi);
    predictKernel->addArg(); // 19: correctHead
    predictKernel->addArg(); // 20: predict

    fullKernel->addArg(posq);
    fullKernel->addArg(correction);
    fullKernel->addArg(velm);
    fullKernel->addArg(force);
    fullKernel->addArg(dofInfo);
    addMixedArg(fullKernel, gravityX);
    addMixedArg(fullKernel, gravityY);
    fullKernel->addArg(xk);
    fullKernel->addArg(vk);
    fullKernel->addArg(phi);
    fullKernel->addArg(); // 10: dt
    fullKernel->addArg(); // 11: ts
    fullKernel->addArg(kinInfo);
    fullKernel->addArg(bodyOf);
    fullKernel->addArg(laws);
    fullKernel->addArg(lawCounts);

    correctKernel->addArg(posq);
    correctKernel->addArg(correction);
    correctKernel->addArg(velm);
    correctKernel->addArg(force);
    correctKernel->addArg(dofInfo);
    addMixedArg(correctKernel, gravityX);
    addMixedArg(correctKernel, gravityY);
    correctKernel->addArg(xk);
    correctKernel->addArg(vk);
    correctKernel->addArg(phi);
    correctKernel->addArg(history);
    correctKernel->addArg(); // 11: head
    correctKernel->addArg(); // 12: dt
    correctKernel->addArg(bodyOf);

    gatherKernel->addArg(xk); // 0: the array permuted
    gatherKernel->addArg(scratch);
    gatherKernel->addArg(permuteMap);
    gatherKernel->addArg(1);
    copyBackKernel->addArg(scratch);
    copyBackKernel->addArg(xk); // 1: the array permuted
    copyBackKernel->addArg(1);
    gather1Kernel->addArg(phi);
    gather1Kernel->addArg(scratch);
    gather1Kernel->addArg(permuteMap);
    copyBack1Kernel->addArg(scratch);
    copyBack1Kernel->addArg(phi);
    gather2Kernel->addArg(history);
    gather2Kernel->addArg(scratch);
    gather2Kernel->addArg(permuteMap);
    gather2Kernel->addArg(12);
    copyBack2Kernel->addArg(scratch);
    copyBack2Kernel->addArg(history);
    copyBack2Kernel->addArg(12);
    gatherIntKernel->addArg(bodyOf);
    gatherIntKernel->addArg(scratchInt);
    gatherIntKernel->addArg(permuteMap);
    copyBackIntKernel->addArg(scratchInt);
    copyBackIntKernel->addArg(bodyOf);
}

void CommonIntegrateDEMAdamsStepKernel::addMixedArg(ComputeKernel& kernel, double value) {
    if (useDouble)
        kernel->addArg(value);
    else
        kernel->addArg((float) value);
}

void CommonIntegrateDEMAdamsStepKernel::setMixedArg(ComputeKernel& kernel, int index, double value) {
    if (useDouble)
        kernel->setArg(index, value);
    else
        kernel->setArg(index, (float) value);
}

void CommonIntegrateDEMAdamsStepKernel::setLawArg(ComputeKernel& kernel, int index, double ts) {
    if (cc.getSupportsDoublePrecision())
        kernel->setArg(index, ts);
    else
        kernel->setArg(index, (float) ts);
}

void CommonIntegrateDEMAdamsStepKernel::setAngleParameters(ContextImpl& context, double ts) {
    // theta(ts) - theta(0) of each body with an angle parameter, summed as the Reference kernel does
    for (const DEMAdamsIntegrator::Body& law : bodies) {
        if (law.angleParameter.empty())
            continue;
        double theta, omega;
        DEMAdamsIntegratorUtilities::computeRotation(law, ts, theta, omega);
        context.setParameter(law.angleParameter, theta);
    }
}

void CommonIntegrateDEMAdamsStepKernel::evaluate(ContextImpl& context) {
    context.calcForcesAndEnergy(true, false, groups);
}

void CommonIntegrateDEMAdamsStepKernel::startupStep(ContextImpl& context, double t) {
    if (!sampleParameter.empty())
        context.setParameter(sampleParameter, t);
    evaluate(context);
    const double half = t + 0.5 * dt, full = t + 1.0 * dt;
    setAngleParameters(context, half);
    head = (head + 3) & 3; // the half-step launch pushes the history first
    halfKernel->setArg(6, head);
    setMixedArg(halfKernel, 7, dt);
    setLawArg(halfKernel, 8, half);
    halfKernel->execute(numParticles);
    evaluate(context);
    setAngleParameters(context, full);
    setMixedArg(fullKernel, 10, dt);
    setLawArg(fullKernel, 11, full);
    fullKernel->execute(numParticles);
}

void CommonIntegrateDEMAdamsStepKernel::adamsStep(ContextImpl& context, double t) {
    if (nstep == DEMAdamsIntegrator::NumStartupSteps) {
        // the last start-up state W_3 enters the history (pushed by the predictor): its one event sample
        if (!sampleParameter.empty())
            context.setParameter(sampleParameter, t);
        evaluate(context);
        pendingPush = true;
    }
    const double ts = t + 1.0 * dt;
    setAngleParameters(context, ts);
    launchPredictor(ts, true);
    if (pec) {
        // the evaluation at the predicted state; its corrector goes into the next predictor
        // launch of this call, or into finishSteps()
        if (!sampleParameter.empty())
            context.setParameter(sampleParameter, ts);
        evaluate(context);
        pendingCorrect = true;
        return;
    }
    evaluate(context);
    correctKernel->setArg(11, head);
    setMixedArg(correctKernel, 12, dt);
    correctKernel->execute(numParticles);
    // the evaluation at the corrected state; its history push goes into the next predictor launch
    // of this call, or into finishSteps()
    if (!sampleParameter.empty())
        context.setParameter(sampleParameter, ts);
    evaluate(context);
    pendingPush = true;
}

void CommonIntegrateDEMAdamsStepKernel::launchPredictor(double ts, bool predict) {
    // what the last evaluation still owes goes in first: the previous PEC step's corrector (its
    // evaluation becomes the new front) or the push of the PECE evaluation / W_3
    const int correctHead = (pendingCorrect ? head : -1);
    if (pendingCorrect || pendingPush)
        head = (head + 3) & 3;
    predictKernel->setArg(6, head);
    setMixedArg(predictKernel, 7, dt);
    setLawArg(predictKernel, 8, ts);
    predictKernel->setArg(17, (int) pendingPush);
    predictKernel->setArg(19, correctHead);
    predictKernel->setArg(20, (int) predict);
    predictKernel->execute(numParticles);
    pendingPush = pendingCorrect = false;
}

void CommonIntegrateDEMAdamsStepKernel::completePending() {
    if (pendingCorrect || pendingPush)
        launchPredictor(time, false);
}

void CommonIntegrateDEMAdamsStepKernel::execute(ContextImpl& context, const DEMAdamsIntegrator& integrator) {
    ContextSelector selector(cc);
    dt = integrator.getStepSize();
    groups = integrator.getIntegrationForceGroups();
    if (numParticles == 0) {
        nstep++;
        time = t0 + (double) nstep * dt;
        return;
    }
    if (nstep < DEMAdamsIntegrator::NumStartupSteps)
        startupStep(context, time);
    else
        adamsStep(context, time);
    nstep++;
    time = t0 + (double) nstep * dt;
    cc.setStepCount(cc.getStepCount() + 1);
    cc.reorderAtoms();
    bool reordered = cc.getAtomsWereReordered();
    stepsSinceSort = (reordered ? 0 : stepsSinceSort + 1);
    if (sortInterval > 0 && stepsSinceSort >= sortInterval) {
        sortAtomsSpatially();
        stepsSinceSort = 0;
        reordered = true;
    }
    if ((pendingPush || pendingCorrect) && reordered) {
        // the forces are in the old atom order: evaluate them again at the same state (the sample
        // parameter is unchanged, so no event sample is taken twice) and complete the step now
        evaluate(context);
        completePending();
    }
}

/** Index of the cell (x, y) of an n x n grid (n a power of 2) along the Hilbert curve. */
static long long hilbertIndex(int n, int x, int y) {
    long long d = 0;
    for (int s = n / 2; s > 0; s /= 2) {
        const int rx = (x & s) > 0, ry = (y & s) > 0;
        d += (long long) s * s * ((3 * rx) ^ ry);
        if (ry == 0) {
            if (rx == 1) {
                x = n - 1 - x;
                y = n - 1 - y;
            }
            swap(x, y);
        }
    }
    return d;
}

void CommonIntegrateDEMAdamsStepKernel::sortAtomsSpatially() {
    if (cc.getUseDoublePrecision())
        sortAtomsSpatially<mm_double4, mm_double4>(false);
    else if (cc.getUseMixedPrecision())
        sortAtomsSpatially<mm_float4, mm_double4>(true);
    else
        sortAtomsSpatially<mm_float4, mm_float4>(false);
}

template <class Real4, class Mixed4>
void CommonIntegrateDEMAdamsStepKernel::sortAtomsSpatially(bool correction) {
    const int n = cc.getNumAtoms();
    vector<Real4> posq, posqCorrection;
    vector<Mixed4> velm;
    cc.getPosq().download(posq);
    cc.getVelm().download(velm);
    if (correction)
        cc.getPosqCorrection().download(posqCorrection);
    vector<double> x(n), y(n);
    for (int i = 0; i < n; i++) {
        x[i] = posq[i].x + (correction ? (double) posqCorrection[i].x : 0.0);
        y[i] = posq[i].y + (correction ? (double) posqCorrection[i].y : 0.0);
    }
    const double minX = *min_element(x.begin(), x.end()), maxX = *max_element(x.begin(), x.end());
    const double minY = *min_element(y.begin(), y.end()), maxY = *max_element(y.begin(), y.end());
    // a grid of about 1 to 4 atoms per cell over the bounding box, at most 2^15 a side
    int side = 1;
    while (side < 32768 && (long long) side * side < n)
        side *= 2;
    const double scale = (side - 1) / max(max(maxX - minX, maxY - minY), 1e-300);
    vector<pair<long long, int> > keys(n);
    for (int i = 0; i < n; i++)
        keys[i] = make_pair(hilbertIndex(side, (int) ((x[i] - minX) * scale), (int) ((y[i] - minY) * scale)), i);
    sort(keys.begin(), keys.end());
    // the padding atoms past n keep their places
    vector<Real4> newPosq(posq), newCorrection(posqCorrection);
    vector<Mixed4> newVelm(velm);
    const vector<int>& oldIndex = cc.getAtomIndex();
    const vector<mm_int4>& oldOffsets = cc.getPosCellOffsets();
    vector<int> index(oldIndex);
    vector<mm_int4> offsets(oldOffsets);
    for (int i = 0; i < n; i++) {
        const int from = keys[i].second;
        newPosq[i] = posq[from];
        newVelm[i] = velm[from];
        if (correction)
            newCorrection[i] = posqCorrection[from];
        index[i] = oldIndex[from];
        offsets[i] = oldOffsets[from];
    }
    cc.getPosq().upload(newPosq);
    cc.getVelm().upload(newVelm);
    if (correction)
        cc.getPosqCorrection().upload(newCorrection);
    cc.setPosCellOffsets(offsets);
    cc.setAtomIndex(index); // uploads the index and runs the reorder listeners (this kernel's, the force's)
}

void CommonIntegrateDEMAdamsStepKernel::finishSteps(ContextImpl& context) {
    ContextSelector selector(cc);
    completePending();
}

double CommonIntegrateDEMAdamsStepKernel::computeKineticEnergy(ContextImpl& context, const DEMAdamsIntegrator& integrator) {
    ContextSelector selector(cc);
    vector<mm_double4> v;
    cc.getVelm().download(v, true);
    // in System order, as the Reference kernel sums
    vector<mm_double4> velocity(numParticles);
    for (int s = 0; s < numParticles; s++)
        velocity[lastOrder[s]] = v[s];
    double energy = 0.0;
    for (int i = 0; i < numParticles; i++) {
        if (bodyData[i] >= 0)
            continue;
        const mm_double4& u = velocity[i];
        const double m = dofData[i].x, inertia = dofData[i].y;
        energy += 0.5 * m * u.x * u.x;
        energy += 0.5 * m * u.y * u.y;
        energy += 0.5 * inertia * u.z * u.z;
    }
    return energy;
}

void CommonIntegrateDEMAdamsStepKernel::getPerDofValues(ContextImpl& context, const string& name, vector<double>& values) {
    const int k = DEMAdamsIntegratorUtilities::getPerDofIndex(name);
    ContextSelector selector(cc);
    vector<vector<double> > state;
    downloadState(lastOrder, state);
    values = state[k];
}

void CommonIntegrateDEMAdamsStepKernel::setPerDofValues(ContextImpl& context, const string& name, const vector<double>& values) {
    const int k = DEMAdamsIntegratorUtilities::getPerDofIndex(name);
    ContextSelector selector(cc);
    vector<vector<double> > state;
    downloadState(lastOrder, state);
    state[k] = values;
    uploadState(lastOrder, state);
}

void CommonIntegrateDEMAdamsStepKernel::createCheckpoint(ContextImpl& context, ostream& stream) {
    // the Reference kernel's layout, in System order
    ContextSelector selector(cc);
    vector<vector<double> > state;
    downloadState(lastOrder, state);
    const vector<double>* arrays[DEMAdamsIntegratorUtilities::NumPerDofArrays];
    for (int k = 0; k < DEMAdamsIntegratorUtilities::NumPerDofArrays; k++)
        arrays[k] = &state[k];
    DEMAdamsIntegratorUtilities::writeCheckpoint(stream, nstep, time, arrays);
}

void CommonIntegrateDEMAdamsStepKernel::loadCheckpoint(ContextImpl& context, istream& stream) {
    vector<vector<double> > state(DEMAdamsIntegratorUtilities::NumPerDofArrays, vector<double>(3 * numParticles));
    vector<double>* arrays[DEMAdamsIntegratorUtilities::NumPerDofArrays];
    for (int k = 0; k < DEMAdamsIntegratorUtilities::NumPerDofArrays; k++)
        arrays[k] = &state[k];
    long long steps;
    double t;
    DEMAdamsIntegratorUtilities::readCheckpoint(stream, steps, t, arrays);
    nstep = steps;
    time = t;
    pendingPush = pendingCorrect = false;
    ContextSelector selector(cc);
    uploadState(lastOrder, state);
}
