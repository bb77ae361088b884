#include "CommonDEMKernels.h"
#include "CommonDEMKernelSources.h"
#include "CommonEnvironment.h"
#include "internal/DEMContactForceImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/common/ComputeForceInfo.h"
#include "openmm/common/ComputeVectorTypes.h"
#include "openmm/common/ContextSelector.h"
#include "openmm/common/NonbondedUtilities.h"
#include "openmm/internal/ContextImpl.h"
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <tuple>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

/**
 * What OpenMM's atom reordering must respect. Every per-particle array of the force follows the
 * atom order (ReorderListener; the contact slots are indexed by System particle), so any two
 * particles may trade places: areParticlesIdentical keeps its default (true). Where no force of
 * the context has a cutoff in the nonbonded utilities (the fused mode: the force's own cell list),
 * the context never reorders atoms, and the particles are declared one group: OpenMM's search for
 * identical molecules, which compares each molecule with every distinct one found so far (System
 * masses included), is then linear instead of quadratic in the media of spread diameters (56 s for
 * 1.1e5 such media on PoCL; docs/gpu.md).
 */
class CommonCalcDEMContactForceKernel::ForceInfo : public ComputeForceInfo {
public:
    explicit ForceInfo(ComputeContext& cc, int numParticles) : cc(cc), numParticles(numParticles) {
    }
    int getNumParticleGroups() {
        return cc.getNonbondedUtilities().getUseCutoff() ? 0 : 1;
    }
    void getParticlesInGroup(int index, vector<int>& particles) {
        particles.resize(numParticles);
        for (int i = 0; i < numParticles; i++)
            particles[i] = i;
    }
    bool areGroupsIdentical(int group1, int group2) {
        return true;
    }
private:
    ComputeContext& cc;
    const int numParticles;
};

/** Re-uploads the per-particle arrays in the context's new atom order. */
class CommonCalcDEMContactForceKernel::ReorderListener : public ComputeContext::ReorderListener {
public:
    explicit ReorderListener(CommonCalcDEMContactForceKernel& owner) : owner(owner) {
    }
    void execute() {
        owner.uploadParticles();
    }
private:
    CommonCalcDEMContactForceKernel& owner;
};

CommonCalcDEMContactForceKernel::CommonCalcDEMContactForceKernel(string name, const Platform& platform, ComputeContext& cc)
    : CalcDEMContactForceKernel(name, platform), cc(cc), hasInitializedKernels(false), useDouble(false),
      includeElastic(true), numParticles(0), numTypes(0), normalLaw(0), tangentialLaw(0), rollingLaw(0),
      eventCapacity(0), threads(0), energyThreads(0), blockSize(0), split(1), numCells(0), cutoff(0),
      candidateReach(0), cellSize(0), lastSampleTime(-1.0), hasSampled(false), samples(0), overlapOrigin(0),
      overlapSteps(0) {
}

CommonCalcDEMContactForceKernel::~CommonCalcDEMContactForceKernel() {
}

void CommonCalcDEMContactForceKernel::setMixedArg(ComputeKernel& kernel, int index, double value) {
    if (useDouble)
        kernel->setArg(index, value);
    else
        kernel->setArg(index, (float) value);
}

void CommonCalcDEMContactForceKernel::uploadMixed(ComputeArray& array, const vector<double>& values) {
    // values: all components of all elements (array.getSize() * components).
    if (useDouble)
        array.upload(values.data(), true);
    else {
        vector<float> v(values.begin(), values.end());
        array.upload(v.data(), true);
    }
}

void CommonCalcDEMContactForceKernel::downloadMixed(ComputeArray& array, vector<double>& values) {
    const size_t count = array.getSize() * array.getElementSize() / (useDouble ? sizeof(double) : sizeof(float));
    values.resize(count);
    if (useDouble)
        array.download(values.data(), true);
    else {
        vector<float> v(count);
        array.download(v.data(), true);
        values.assign(v.begin(), v.end());
    }
}

void CommonCalcDEMContactForceKernel::readParameters(const DEMContactForce& force) {
    numTypes = force.getNumTypes();
    normalLaw = force.getNormalLaw();
    tangentialLaw = force.getTangentialLaw();
    rollingLaw = force.getRollingLaw();
    cutoff = force.getCutoffDistance();
    DEMContactForceImpl::getParticleArrays(force, radius, type, role, body, segment, normalX, normalY, arcs,
                                           rotationSlot);
    // The quick test's reach of a boundary pair: the cutoff with a margin for single-precision
    // positions; that of a medium pair is 1.001 (R_i + R_j). A cell is 1% wider than the larger,
    // so that the floor of x / side cannot put two particles in range two cells apart.
    candidateReach = cutoff * (1.0 + 1e-4) + 1e-4;
    double largestMedium = 0.0;
    for (int i = 0; i < numParticles; i++)
        if (role[i] != DEMContactForce::Boundary)
            largestMedium = max(largestMedium, radius[i]);
    cellSize = 1.01 * max(candidateReach, 2.002 * largestMedium);
}

void CommonCalcDEMContactForceKernel::uploadParticles() {
    // particleParams (media: radius, 0, 0, 0; boundary arcs: 0, body-frame nx, ny, curvature), arcStart
    // and arcEnd (boundary arcs: their joint lines t, h, c, s) and particleInfo (type, role, rotation
    // slot, 0), in the context's atom order; padding
    // atoms are media of radius 0 (they never interact); radiusRole holds (radius, role) for the
    // quick test.
    const int padded = cc.getPaddedNumAtoms();
    const vector<int>& order = cc.getAtomIndex();
    vector<double> params(4 * padded, 0.0), start(4 * padded, 0.0), end(4 * padded, 0.0);
    vector<mm_int4> info(padded, mm_int4(0, 0, -1, 0));
    for (int s = 0; s < numParticles; s++) {
        const int i = order[s];
        const bool arc = (role[i] == DEMContactForce::Boundary);
        params[4 * s] = (arc ? 0.0 : radius[i]);
        params[4 * s + 1] = normalX[i];
        params[4 * s + 2] = normalY[i];
        params[4 * s + 3] = arcs[9 * (size_t) i];
        for (int k = 0; k < 4; k++) {
            start[4 * s + k] = arcs[9 * (size_t) i + 1 + k];
            end[4 * s + k] = arcs[9 * (size_t) i + 5 + k];
        }
        info[s] = mm_int4(type[i], role[i], rotationSlot[i], 0);
    }
    uploadMixed(particleParams, params);
    uploadMixed(arcStart, start);
    uploadMixed(arcEnd, end);
    particleInfo.upload(info);
    vector<double> quick(2 * padded, 0.0);
    for (int s = 0; s < numParticles; s++) {
        quick[2 * s] = radius[order[s]];
        quick[2 * s + 1] = (info[s].y == DEMContactForce::Boundary ? 1.0 : 0.0);
    }
    if (cc.getUseDoublePrecision())
        radiusRole.upload(quick.data(), true);
    else {
        vector<float> v(quick.begin(), quick.end());
        radiusRole.upload(v.data(), true);
    }
}

void CommonCalcDEMContactForceKernel::initialize(const System& system, const DEMContactForce& force) {
    ContextSelector selector(cc);
    numParticles = system.getNumParticles();
    includeElastic = force.getIncludeElastic();
    rotatingBodies = force.getRotatingBodies();
    useDouble = cc.getUseDoublePrecision() || cc.getUseMixedPrecision();
    readParameters(force);
    cc.addForce(new ForceInfo(cc, numParticles));

    const int padded = cc.getPaddedNumAtoms();
    const int mixedSize = (useDouble ? sizeof(double) : sizeof(float));
    const int slots = max(1, numParticles) * SlotsPerParticle;
    eventCapacity = max(4096, 2 * numParticles);
    particleParams.initialize(cc, padded, 4 * mixedSize, "demParticleParams");
    arcStart.initialize(cc, padded, 4 * mixedSize, "demArcStart");
    arcEnd.initialize(cc, padded, 4 * mixedSize, "demArcEnd");
    particleInfo.initialize<mm_int4>(cc, padded, "demParticleInfo");
    radiusRole.initialize(cc, padded, 2 * (cc.getUseDoublePrecision() ? sizeof(double) : sizeof(float)),
                          "demRadiusRole");
    rotations.initialize(cc, max((size_t) 1, rotatingBodies.size()), 2 * mixedSize, "demRotations");
    pairParams.initialize(cc, 8 * numTypes * numTypes, mixedSize, "demPairParams");
    slotPartner.initialize<int>(cc, slots, "demSlotPartner");
    slotSeen.initialize<int>(cc, slots, "demSlotSeen");
    slotA.initialize(cc, slots, 4 * mixedSize, "demSlotA");
    slotB.initialize(cc, slots, 4 * mixedSize, "demSlotB");
    slotClose.initialize(cc, slots, mixedSize, "demSlotClose");
    boundaryBody.initialize<int>(cc, max(1, numParticles), "demBoundaryBody");
    touchCount.initialize<int>(cc, max(1, numParticles), "demTouchCount");
    touchPartner.initialize<int>(cc, slots, "demTouchPartner");
    touchA.initialize(cc, slots, 4 * mixedSize, "demTouchA");
    touchB.initialize(cc, slots, 4 * mixedSize, "demTouchB");
    lostCount.initialize<int>(cc, 1, "demLostCount");
    eventCount.initialize<int>(cc, 1, "demEventCount");
    stepOverlap.initialize<int>(cc, OverlapRecordCapacity, "demStepOverlap");
    nextChunk.initialize<int>(cc, 1, "demNextChunk");
    eventIds.initialize<mm_int4>(cc, eventCapacity, "demEventIds");
    eventA.initialize(cc, eventCapacity, 4 * mixedSize, "demEventA");
    eventB.initialize(cc, eventCapacity, 4 * mixedSize, "demEventB");
    cellNext.initialize<int>(cc, padded, "demCellNext");
    // zeroed by the context before every evaluation, in the launch that clears its force buffers
    // (the cell lists too, from the first evaluation: layCellLists)
    cc.addAutoclearBuffer(nextChunk);

    uploadParticles();
    uploadPairTable(force);
    angles.assign(rotatingBodies.size(), 0.0);
    vector<double> cs(2 * rotations.getSize(), 0.0);
    for (size_t k = 0; k < rotations.getSize(); k++)
        cs[2 * k] = 1.0;
    uploadMixed(rotations, cs);
    vector<int> bodies(boundaryBody.getSize(), -1);
    for (int i = 0; i < numParticles; i++)
        bodies[i] = (role[i] == DEMContactForce::Boundary ? body[i] : -1);
    boundaryBody.upload(bodies);
    slotPartner.upload(vector<int>(slots, -1));
    slotSeen.upload(vector<int>(slots, 0));
    touchCount.upload(vector<int>(touchCount.getSize(), 0));
    lostCount.upload(vector<int>(1, 0));
    eventCount.upload(vector<int>(1, 0));
    stepOverlap.upload(vector<int>(OverlapRecordCapacity, 0));
    nextChunk.upload(vector<int>(1, 0));
    cc.addReorderListener(new ReorderListener(*this));
}

void CommonCalcDEMContactForceKernel::copyParametersToContext(ContextImpl& context, const DEMContactForce& force) {
    // particle count, includeElastic and rotating bodies are checked by DEMContactForceImpl
    if (force.getNumTypes() != numTypes)
        throw OpenMMException("DEMContactForce.updateParametersInContext: the number of types changed; "
                              "build a new Context instead");
    ContextSelector selector(cc);
    readParameters(force);
    uploadParticles();
    uploadPairTable(force);
}

void CommonCalcDEMContactForceKernel::uploadPairTable(const DEMContactForce& force) {
    vector<double> table(8 * numTypes * numTypes, 0.0);
    for (int a = 0; a < numTypes; a++)
        for (int b = 0; b < numTypes; b++) {
            double* p = &table[8 * (a * numTypes + b)];
            force.getPairParameters(a, b, p[0], p[1], p[2], p[3], p[4], p[5]);
        }
    uploadMixed(pairParams, table);
}

int CommonCalcDEMContactForceKernel::layCellLists() {
    // The torus of cell lists (docs/gpu.md), from the atoms' extent at the first evaluation:
    // columns and rows powers of two that cover the extent's cells plus a margin of 3. NUM_CELLS is
    // the power of two >= 2 N (at least 256) or, where the extent has more cells (a sparse layout,
    // such as a batch of sections with room between them), >= their number, up to 16 N lists. Lists
    // to spare double the smaller side in turn (room for the atoms to spread); where the extent
    // needs more, the larger side is halved until they fit (lists then also hold atoms of far cells,
    // which the distance test rejects). Each side has at least 4 cells, so the cells around an atom
    // never share a list.
    double xmin = 0, xmax = 0, ymin = 0, ymax = 0;
    auto extent = [&](const auto& q) {
        xmin = xmax = q[0].x;
        ymin = ymax = q[0].y;
        for (int i = 1; i < numParticles; i++) {
            xmin = min(xmin, (double) q[i].x);
            xmax = max(xmax, (double) q[i].x);
            ymin = min(ymin, (double) q[i].y);
            ymax = max(ymax, (double) q[i].y);
        }
    };
    if (cc.getUseDoublePrecision()) {
        vector<mm_double4> q;
        cc.getPosq().download(q);
        extent(q);
    }
    else {
        vector<mm_float4> q;
        cc.getPosq().download(q);
        extent(q);
    }
    auto bitsFor = [&](double span) {
        int bits = 2;
        while (bits < 30 && (double) (1 << bits) < span / cellSize + 3.0)
            bits++;
        return bits;
    };
    int bitsX = bitsFor(xmax - xmin), bitsY = bitsFor(ymax - ymin);
    auto bitsOf = [](long long count) {
        int bits = 0;
        while ((1LL << bits) < count)
            bits++;
        return bits;
    };
    const long long atoms = max(1, numParticles);
    const int total = max(bitsOf(max(256LL, 2 * atoms)), min(bitsX + bitsY, bitsOf(16 * atoms)));
    numCells = 1 << total;
    while (bitsX + bitsY > total) {
        if (bitsX >= bitsY)
            bitsX--;
        else
            bitsY--;
    }
    while (bitsX + bitsY < total) {
        if (bitsX <= bitsY)
            bitsX++;
        else
            bitsY++;
    }
    // Lists hold atom + 1, 0 ending a list: the context's clearing empties them before every later
    // evaluation; this one (already cleared for) starts from an upload of zeros.
    cellHead.initialize<int>(cc, numCells, "demCellHead");
    cellHead.upload(vector<int>(numCells, 0));
    cc.addAutoclearBuffer(cellHead);
    return min(max(bitsX, 2), total - 2);
}

void CommonCalcDEMContactForceKernel::createKernels(ContextImpl& context) {
    map<string, string> defines;
    // Work items: split per atom (docs/gpu.md): as many as make about SplitTarget items, at most 5
    // (one per cell of the half shell), or VIBRO_DEM_THREADS_PER_PARTICLE where set (1-5). The
    // platform caps the work groups of a launch; they take the other chunks on demand. An evaluation
    // with energy has at most one work item per entry of the energy buffer.
    split = (int) min((long long) CellsPerAtom, max(1LL, ((long long) SplitTarget + cc.getNumAtoms() - 1) / max(1, cc.getNumAtoms())));
    split = integerFromEnvironment("DEMContactForce", "VIBRO_DEM_THREADS_PER_PARTICLE", 1, CellsPerAtom, split,
                                   "chosen by the system size");
    blockSize = 128;
    defines["GRID_BITS"] = cc.intToString(layCellLists());
    threads = (cc.getNumAtoms() * split + blockSize - 1) / blockSize * blockSize;
    energyThreads = max(1, min(threads, (int) cc.getEnergyBuffer().getSize()) / blockSize) * blockSize;
    defines["NUM_ATOMS"] = cc.intToString(cc.getNumAtoms());
    defines["PADDED_NUM_ATOMS"] = cc.intToString(cc.getPaddedNumAtoms());
    defines["WORK_GROUP_SIZE"] = cc.intToString(blockSize);
    defines["NUM_TYPES"] = cc.intToString(numTypes);
    defines["NUM_CELLS"] = cc.intToString(numCells);
    defines["SLOTS"] = cc.intToString(SlotsPerParticle);
    if (includeElastic)
        defines["FUSED"] = "1";
    if (cc.getUseMixedPrecision())
        defines["USE_MIXED_PRECISION"] = "1";
    if (context.getPlatform().getName() == "CUDA")
        defines["DEM_CUDA"] = "1";
    ComputeProgram program = cc.compileProgram(CommonDEMKernelSources::demContactLaws + CommonDEMKernelSources::demContact,
                                               defines);
    linkCellsKernel = program->createKernel("linkDEMCells");
    pairKernel = program->createKernel("computeDEMContacts");
    closeKernel = program->createKernel("closeDEMContacts");
    rotationKernel = program->createKernel("setDEMRotations");
    ArrayInterface& correction = (cc.getUseMixedPrecision() ? cc.getPosqCorrection() : cc.getPosq());
    linkCellsKernel->addArg(cc.getPosq());
    linkCellsKernel->addArg(correction);
    linkCellsKernel->addArg(); // 2: invCellSize
    linkCellsKernel->addArg(cellHead);
    linkCellsKernel->addArg(cellNext);
    pairKernel->addArg(cc.getLongForceBuffer());
    pairKernel->addArg(cc.getEnergyBuffer());
    pairKernel->addArg(cc.getPosq());
    pairKernel->addArg(correction);
    pairKernel->addArg(cc.getVelm());
    pairKernel->addArg(particleParams);
    pairKernel->addArg(particleInfo);
    pairKernel->addArg(rotations);
    pairKernel->addArg(pairParams);
    for (int i = 0; i < 4; i++)
        pairKernel->addArg(); // 9-12: normalLaw, tangentialLaw, rollingLaw, cutoffSquared
    pairKernel->addArg();     // 13: includeEnergy
    pairKernel->addArg(cc.getAtomIndexArray());
    pairKernel->addArg();     // 15: doSample
    pairKernel->addArg(touchCount);
    pairKernel->addArg(touchPartner);
    pairKernel->addArg(touchA);
    pairKernel->addArg(touchB);
    pairKernel->addArg(lostCount);
    pairKernel->addArg(cellHead);
    pairKernel->addArg(cellNext);
    pairKernel->addArg(); // 23: invCellSize
    pairKernel->addArg(radiusRole);
    pairKernel->addArg(); // 25: checkSquared
    pairKernel->addArg(stepOverlap);
    pairKernel->addArg(); // 27: overlapStep
    pairKernel->addArg(split);
    pairKernel->addArg(nextChunk);
    pairKernel->addArg(arcStart);
    pairKernel->addArg(arcEnd);

    for (int i = 0; i < 4; i++)
        closeKernel->addArg(); // 0-3: mode, serial, sampleTime, sampleDt
    closeKernel->addArg(boundaryBody);
    closeKernel->addArg(slotPartner);
    closeKernel->addArg(slotSeen);
    closeKernel->addArg(slotA);
    closeKernel->addArg(slotB);
    closeKernel->addArg(slotClose);
    closeKernel->addArg(touchCount);
    closeKernel->addArg(touchPartner);
    closeKernel->addArg(touchA);
    closeKernel->addArg(touchB);
    closeKernel->addArg(lostCount);
    closeKernel->addArg(eventCount);
    closeKernel->addArg(eventCapacity);
    closeKernel->addArg(eventIds);
    closeKernel->addArg(eventA);
    closeKernel->addArg(eventB);

    rotationKernel->addArg(rotations);
    for (int i = 0; i < 2 + 2 * RotationsPerLaunch; i++)
        rotationKernel->addArg(); // 1: first, 2: count, 3, 4: cos, sin of the first body, ...
    hasInitializedKernels = true;
}

double CommonCalcDEMContactForceKernel::execute(ContextImpl& context, bool includeForces, bool includeEnergy) {
    if (numParticles == 0)
        return 0.0;
    ContextSelector selector(cc);
    if (!hasInitializedKernels)
        createKernels(context);

    // Rotation of the boundary normals of rotating bodies: where an angle changed (every stage time
    // of a rotating body), the (cos, sin) of the angles go to the device as the arguments of
    // setDEMRotations launches, RotationsPerLaunch bodies each, queued like the pair kernel; a copy
    // from host memory would make the host wait for the device's queue at every evaluation.
    bool rotated = false;
    for (size_t k = 0; k < rotatingBodies.size(); k++) {
        double angle = context.getParameter(DEMContactForce::bodyAngleParameter(rotatingBodies[k]));
        if (angle != angles[k]) {
            angles[k] = angle;
            rotated = true;
        }
    }
    if (rotated)
        for (size_t first = 0; first < angles.size(); first += RotationsPerLaunch) {
            const int count = (int) min((size_t) RotationsPerLaunch, angles.size() - first);
            rotationKernel->setArg(1, (int) first);
            rotationKernel->setArg(2, count);
            for (int k = 0; k < RotationsPerLaunch; k++) {
                const double angle = (k < count ? angles[first + k] : 0.0);
                setMixedArg(rotationKernel, 3 + 2 * k, cos(angle));
                setMixedArg(rotationKernel, 4 + 2 * k, sin(angle));
            }
            rotationKernel->execute(1);
        }

    // An event sample is due when the sample-time parameter changed.
    const double sampleTime = context.getParameter(DEMContactForce::sampleTimeParameter());
    const bool requestSample = (sampleTime != lastSampleTime);
    double sampleDt = 0.0;
    if (requestSample) {
        sampleDt = (hasSampled ? sampleTime - lastSampleTime : 0.0);
        lastSampleTime = sampleTime;
        hasSampled = true;
        samples++;
    }
    if (!includeForces && !includeEnergy && !requestSample)
        return 0.0;
    pairKernel->setArg(9, normalLaw);
    pairKernel->setArg(10, tangentialLaw);
    pairKernel->setArg(11, rollingLaw);
    pairKernel->setArg(13, (int) includeEnergy);
    pairKernel->setArg(15, (int) requestSample);
    setMixedArg(pairKernel, 12, cutoff * cutoff);
    const double check = candidateReach * candidateReach;
    if (cc.getUseDoublePrecision())
        pairKernel->setArg(25, check);
    else
        pairKernel->setArg(25, (float) check);
    setMixedArg(linkCellsKernel, 2, 1.0 / cellSize);
    setMixedArg(pairKernel, 23, 1.0 / cellSize);
    pairKernel->setArg(27, includeForces ? overlapRecordStep(context) : -1);
    linkCellsKernel->execute(numParticles);
    pairKernel->execute(includeEnergy ? energyThreads : threads, blockSize);
    if (requestSample) {
        closeKernel->setArg(0, 0);
        closeKernel->setArg(1, samples);
        setMixedArg(closeKernel, 2, sampleTime);
        setMixedArg(closeKernel, 3, sampleDt);
        closeKernel->execute(numParticles);
    }
    return 0.0;
}

int CommonCalcDEMContactForceKernel::overlapRecordStep(ContextImpl& context) {
    const int step = (int) min((long long) DEMContactForce::MaxOverlapRecordSteps - 1,
                               max(0LL, context.getStepCount() - overlapOrigin));
    if (step >= (int) stepOverlap.getSize()) {
        // rare (a read at least every OverlapRecordCapacity steps never gets here): keep what the
        // record holds in an array twice as long, or as long as the step needs
        vector<int> kept;
        stepOverlap.download(kept);
        const int size = min(DEMContactForce::MaxOverlapRecordSteps, max(2 * (int) kept.size(), step + 1));
        kept.resize(size, 0);
        stepOverlap.resize(size);
        stepOverlap.upload(kept);
        pairKernel->setArg(26, stepOverlap);
    }
    overlapSteps = max(overlapSteps, step + 1);
    return step;
}

void CommonCalcDEMContactForceKernel::getStepMaxOverlapFractions(ContextImpl& context, vector<double>& fractions) {
    fractions.assign(overlapSteps, 0.0);
    if (overlapSteps > 0) {
        ContextSelector selector(cc);
        // the pair kernel keeps the floats' bits as ints: non-negative floats order as their bits
        vector<int> bits;
        stepOverlap.download(bits);
        for (int k = 0; k < overlapSteps; k++) {
            float fraction;
            memcpy(&fraction, &bits[k], sizeof(float));
            fractions[k] = fraction;
        }
        cc.clearBuffer(stepOverlap);
    }
    overlapSteps = 0;
    overlapOrigin = context.getStepCount();
}

void CommonCalcDEMContactForceKernel::drainEvents(ContextImpl& context, vector<double>& events) {
    if (numParticles == 0)
        return;
    ContextSelector selector(cc);
    if (!hasInitializedKernels)
        createKernels(context);
    // Records: (serial of the closing sample, boundary, medium) -> 8 values, sorted on the host.
    vector<tuple<int, int, int, vector<double> > > records;
    while (true) {
        vector<int> count;
        eventCount.download(count);
        const int n = min(count[0], eventCapacity);
        if (n > 0) {
            vector<mm_int4> ids;
            vector<double> a, b;
            eventIds.download(ids);
            downloadMixed(eventA, a);
            downloadMixed(eventB, b);
            for (int k = 0; k < n; k++) {
                vector<double> values(a.begin() + 4 * k, a.begin() + 4 * k + 4);
                values.insert(values.end(), b.begin() + 4 * k, b.begin() + 4 * k + 4);
                records.emplace_back(ids[k].z, ids[k].y, ids[k].x, values);
            }
        }
        eventCount.upload(vector<int>(1, 0));
        if (n < eventCapacity)
            break;
        // The buffer was full: store the pending contacts and read again.
        closeKernel->setArg(0, 1);
        closeKernel->setArg(1, samples);
        setMixedArg(closeKernel, 2, 0.0);
        setMixedArg(closeKernel, 3, 0.0);
        closeKernel->execute(numParticles);
    }
    vector<int> lost;
    lostCount.download(lost);
    if (lost[0] > 0)
        throw OpenMMException("DEMContactForce: " + to_string(lost[0]) + " boundary contacts could not be recorded "
                              "because a particle touched more than " + to_string(SlotsPerParticle) +
                              " boundary pseudo-particles at once; coarsen the boundary segments");
    // in order of the closing sample, then of the key (medium, body) as the Reference kernel
    sort(records.begin(), records.end(), [this](const tuple<int, int, int, vector<double> >& x,
                                                const tuple<int, int, int, vector<double> >& y) {
        return make_tuple(get<0>(x), get<2>(x), body[get<1>(x)]) < make_tuple(get<0>(y), get<2>(y), body[get<1>(y)]);
    });
    for (const auto& r : records) {
        const int j = get<1>(r), i = get<2>(r);
        const vector<double>& v = get<3>(r);
        // segment, body, particle, t_start, duration, v_n, v_t, f_max, delta_max, w_n, w_t
        double record[DEMContactForce::NumEventFields] = {(double) segment[j], (double) body[j], (double) i,
                v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]};
        events.insert(events.end(), record, record + DEMContactForce::NumEventFields);
    }
}

void CommonCalcDEMContactForceKernel::getContactState(ContextImpl& context, vector<double>& state) {
    state.clear();
    state.push_back(lastSampleTime);
    state.push_back(hasSampled ? 1.0 : 0.0);
    if (numParticles == 0)
        return;
    ContextSelector selector(cc);
    vector<int> partner;
    vector<double> a, b;
    slotPartner.download(partner);
    downloadMixed(slotA, a);
    downloadMixed(slotB, b);
    vector<pair<pair<int, int>, int> > open; // ((medium, body), slot), in the Reference kernel's order
    for (size_t k = 0; k < partner.size(); k++)
        if (partner[k] >= 0)
            open.push_back(make_pair(make_pair((int) (k / SlotsPerParticle), body[partner[k]]), (int) k));
    sort(open.begin(), open.end());
    for (const auto& entry : open) {
        const int k = entry.second;
        double record[DEMContactForce::NumContactStateFields] = {(double) entry.first.first, (double) partner[k],
                a[4 * k], a[4 * k + 1], a[4 * k + 2], a[4 * k + 3], b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]};
        state.insert(state.end(), record, record + DEMContactForce::NumContactStateFields);
    }
}

void CommonCalcDEMContactForceKernel::setContactState(ContextImpl& context, const vector<double>& state) {
    const int header = DEMContactForce::NumContactStateHeader, fields = DEMContactForce::NumContactStateFields;
    if (state.size() < (size_t) header || (state.size() - header) % fields != 0)
        throw OpenMMException("DEMContactForce.setContactState: state has " + to_string(state.size()) +
                              " values; it must be the vector returned by getContactState");
    const int slots = max(1, numParticles) * SlotsPerParticle;
    vector<int> partner(slots, -1), seen(slots, 0);
    vector<double> a(4 * slots, 0.0), b(4 * slots, 0.0);
    for (size_t k = header; k < state.size(); k += fields) {
        const int i = (int) state[k], j = (int) state[k + 1];
        if (i < 0 || i >= numParticles || j < 0 || j >= numParticles || role[j] != DEMContactForce::Boundary)
            throw OpenMMException("DEMContactForce.setContactState: contact (" + to_string(i) + ", " + to_string(j) +
                                  ") is not a (medium, boundary) pair of this System");
        // a repeated (medium, body) keeps its last record, as in the Reference kernel
        int s = i * SlotsPerParticle;
        while (s < (i + 1) * SlotsPerParticle && partner[s] != -1 && body[partner[s]] != body[j])
            s++;
        if (s == (i + 1) * SlotsPerParticle)
            throw OpenMMException("DEMContactForce.setContactState: particle " + to_string(i) + " has more than " +
                                  to_string(SlotsPerParticle) + " open contacts");
        partner[s] = j;
        for (int f = 0; f < 4; f++) {
            a[4 * s + f] = state[k + 2 + f];
            b[4 * s + f] = state[k + 6 + f];
        }
    }
    if (numParticles == 0)
        return;
    ContextSelector selector(cc);
    slotPartner.upload(partner);
    slotSeen.upload(seen);
    uploadMixed(slotA, a);
    uploadMixed(slotB, b);
    touchCount.upload(vector<int>(touchCount.getSize(), 0));
    lastSampleTime = state[0];
    hasSampled = (state[1] != 0.0);
}
