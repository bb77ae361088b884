#include "ReferenceDEMKernels.h"
#include "internal/DEMContactForceImpl.h"
#include "internal/DEMContactLaws.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"
#include <algorithm>
#include <cmath>
#include <map>
#include <tuple>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

static_assert(DEMContactForce::Hertz == DEM_NORMAL_HERTZ &&
              DEMContactForce::HertzKuwabaraKono == DEM_NORMAL_KUWABARA_KONO &&
              DEMContactForce::HertzTsuji == DEM_NORMAL_TSUJI && DEMContactForce::Linear == DEM_NORMAL_LINEAR &&
              DEMContactForce::TangentialNone == DEM_TANGENTIAL_NONE &&
              DEMContactForce::Coulomb == DEM_TANGENTIAL_COULOMB &&
              DEMContactForce::RollingNone == DEM_ROLLING_NONE &&
              DEMContactForce::RollingConstant == DEM_ROLLING_CONSTANT,
              "the law numbers of DEMContactLaws.h are those of DEMContactForce");

static vector<Vec3>& extractPositions(ContextImpl& context) {
    ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
    return *data->positions;
}

static vector<Vec3>& extractVelocities(ContextImpl& context) {
    ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
    return *data->velocities;
}

static vector<Vec3>& extractForces(ContextImpl& context) {
    ReferencePlatform::PlatformData* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
    return *data->forces;
}

ReferenceCalcDEMContactForceKernel::ReferenceCalcDEMContactForceKernel(string name, const Platform& platform,
                                                                       shared_ptr<DEMThreadTeam> team)
    : CalcDEMContactForceKernel(name, platform), numParticles(0), numTypes(0), numThreads(team ? team->size() : 1),
      listValid(false), skin(0), team(team), wantContacts(false), overlapOrigin(0), lastSampleTime(-1.0),
      hasSampled(false) {
}

void ReferenceCalcDEMContactForceKernel::readParameters(const DEMContactForce& force) {
    numTypes = force.getNumTypes();
    normalLaw = force.getNormalLaw();
    tangentialLaw = force.getTangentialLaw();
    rollingLaw = force.getRollingLaw();
    cutoff = force.getCutoffDistance();
    skin = SkinFraction * cutoff;
    DEMContactForceImpl::getParticleArrays(force, radius, type, role, body, segment, normalX, normalY, arcs,
                                           rotationSlot);
    pairs.resize(numTypes * numTypes);
    for (int a = 0; a < numTypes; a++)
        for (int b = 0; b < numTypes; b++) {
            Pair& p = pairs[a * numTypes + b];
            force.getPairParameters(a, b, p.eStar, p.damping, p.kn, p.mu, p.gammaT, p.muR);
        }
    listValid = false; // radii, types and the cutoff enter the list and its pair constants
}

void ReferenceCalcDEMContactForceKernel::initialize(const System& system, const DEMContactForce& force) {
    numParticles = system.getNumParticles();
    includeElastic = force.getIncludeElastic();
    rotatingBodies = force.getRotatingBodies();
    readParameters(force);
    invMass.resize(numParticles);
    for (int i = 0; i < numParticles; i++) {
        double m = system.getParticleMass(i);
        invMass[i] = (role[i] == DEMContactForce::Boundary || m == 0.0) ? 0.0 : 1.0 / m;
    }
    cosAngle.assign(rotatingBodies.size(), 1.0);
    sinAngle.assign(rotatingBodies.size(), 0.0);
    threadForces.resize(numThreads);
    threadEnergy.resize(numThreads);
    threadOverlap.assign(numThreads, 0.0);
    threadMoved.resize(numThreads);
    threadContacts.resize(numThreads);
}

void ReferenceCalcDEMContactForceKernel::copyParametersToContext(ContextImpl& context, const DEMContactForce& force) {
    // particle count, includeElastic and rotating bodies are checked by DEMContactForceImpl
    readParameters(force);
}

bool ReferenceCalcDEMContactForceKernel::gather(int thread, const vector<Vec3>& pos, const vector<Vec3>& vel) {
    const int begin = (int) ((long long) numParticles * thread / numThreads);
    const int end = (int) ((long long) numParticles * (thread + 1) / numThreads);
    const double limit2 = 0.25 * skin * skin;
    bool moved = false;
    for (int s = begin; s < end; s++) {
        const int p = order[s];
        Particle& q = particles[s];
        q.x = pos[p][0];
        q.y = pos[p][1];
        q.vx = vel[p][0];
        q.vy = vel[p][1];
        q.w = vel[p][2];
        const double dx = q.x - buildX[s], dy = q.y - buildY[s];
        // also true for a non-finite position: the rebuild then reports it
        moved |= !(dx * dx + dy * dy <= limit2);
    }
    return moved;
}

void ReferenceCalcDEMContactForceKernel::buildList(const vector<Vec3>& pos, const vector<Vec3>& vel) {
    double xmin = pos[0][0], xmax = xmin, ymin = pos[0][1], ymax = ymin;
    for (int i = 0; i < numParticles; i++) {
        if (!isfinite(pos[i][0]) || !isfinite(pos[i][1]))
            throw OpenMMException("DEMContactForce: the position of particle " + to_string(i) +
                                  " is not finite (NaN or infinite); reduce the time step or check the "
                                  "initial overlaps");
        xmin = min(xmin, pos[i][0]);
        xmax = max(xmax, pos[i][0]);
        ymin = min(ymin, pos[i][1]);
        ymax = max(ymax, pos[i][1]);
    }
    // Cells at least as large as the list cutoff; grown while there would be far more cells than particles.
    const double listCutoff = cutoff + skin;
    double cellSize = listCutoff;
    const double maxCells = 4.0 * numParticles + 64.0;
    while ((floor((xmax - xmin) / cellSize) + 1.0) * (floor((ymax - ymin) / cellSize) + 1.0) > maxCells)
        cellSize *= 1.5;
    const int cellsX = (int) floor((xmax - xmin) / cellSize) + 1;
    const int cellsY = (int) floor((ymax - ymin) / cellSize) + 1;
    const int numCells = cellsX * cellsY;
    vector<int> cellStart(numCells + 1, 0), particleCell(numParticles);
    for (int i = 0; i < numParticles; i++) {
        int cx = min(cellsX - 1, (int) ((pos[i][0] - xmin) / cellSize));
        int cy = min(cellsY - 1, (int) ((pos[i][1] - ymin) / cellSize));
        particleCell[i] = cy * cellsX + cx;
        cellStart[particleCell[i] + 1]++;
    }
    for (int c = 0; c < numCells; c++)
        cellStart[c + 1] += cellStart[c];
    order.resize(numParticles);
    vector<int> fill(cellStart.begin(), cellStart.end() - 1), rank(numParticles);
    for (int i = 0; i < numParticles; i++) {
        rank[i] = fill[particleCell[i]]++;
        order[rank[i]] = i;
    }
    // Per-particle data in cell order.
    particles.resize(numParticles);
    buildX.resize(numParticles);
    buildY.resize(numParticles);
    boundaryOf.resize(numParticles);
    boundaryNormalX.resize(numParticles);
    boundaryNormalY.resize(numParticles);
    boundaryArc.resize(9 * (size_t) numParticles);
    boundarySlot.resize(numParticles);
    auto fillParticles = [&]() {
        for (int s = 0; s < numParticles; s++) {
            const int p = order[s];
            particles[s] = Particle{pos[p][0], pos[p][1], vel[p][0], vel[p][1], vel[p][2], radius[p]};
            buildX[s] = pos[p][0];
            buildY[s] = pos[p][1];
            boundaryOf[s] = (role[p] == DEMContactForce::Boundary);
            boundaryNormalX[s] = normalX[p];
            boundaryNormalY[s] = normalY[p];
            copy(&arcs[9 * (size_t) p], &arcs[9 * (size_t) p + 9], &boundaryArc[9 * (size_t) s]);
            boundarySlot[s] = rotationSlot[p];
        }
    };
    fillParticles();
    // Pairs closer than the list cutoff (half shell of cells: the own cell, later particles only, and
    // four forward cells), as (medium, other): media partners and boundary partners apart.
    const double listCutoff2 = listCutoff * listCutoff;
    static const int shellX[4] = {1, -1, 0, 1};
    static const int shellY[4] = {0, 1, 1, 1};
    vector<pair<int, int> > mediaPairs, boundaryPairs;
    for (int s = 0; s < numParticles; s++) {
        const int cell = particleCell[order[s]];
        const int cx = cell % cellsX, cy = cell / cellsX;
        for (int k = -1; k < 4; k++) {
            int first, last;
            if (k < 0) {
                first = s + 1;
                last = cellStart[cell + 1];
            }
            else {
                const int nx = cx + shellX[k], ny = cy + shellY[k];
                if (nx < 0 || nx >= cellsX || ny >= cellsY)
                    continue;
                first = cellStart[ny * cellsX + nx];
                last = cellStart[ny * cellsX + nx + 1];
            }
            for (int t = first; t < last; t++) {
                const bool bs = boundaryOf[s], bt = boundaryOf[t];
                if (bs && bt)
                    continue;
                const double sx = buildX[s] - buildX[t], sy = buildY[s] - buildY[t];
                if (sx * sx + sy * sy >= listCutoff2)
                    continue;
                if (bs || bt)
                    boundaryPairs.push_back(bs ? make_pair(t, s) : make_pair(s, t));
                else
                    mediaPairs.push_back(make_pair(s, t));
            }
        }
    }
    if (!team) {
        // The Reference platform: rows and entries in System order, so that the order of every
        // particle's force sum, and the result to the last bit, do not depend on where the list
        // was built (a restored Context builds it elsewhere than the run it continues did).
        for (auto& q : mediaPairs)
            q = make_pair(min(order[q.first], order[q.second]), max(order[q.first], order[q.second]));
        for (auto& q : boundaryPairs)
            q = make_pair(order[q.first], order[q.second]);
        sort(mediaPairs.begin(), mediaPairs.end());
        sort(boundaryPairs.begin(), boundaryPairs.end());
        for (int i = 0; i < numParticles; i++)
            order[i] = i;
        fillParticles();
    }
    // Rows (counting sort by the medium), media entries first, and the pair constants of each entry.
    rowStart.assign(numParticles + 1, 0);
    for (const auto& p : mediaPairs)
        rowStart[p.first + 1]++;
    for (const auto& p : boundaryPairs)
        rowStart[p.first + 1]++;
    for (int s = 0; s < numParticles; s++)
        rowStart[s + 1] += rowStart[s];
    entries.resize(rowStart[numParticles]);
    mediaEnd.resize(numParticles);
    vector<int> next(rowStart.begin(), rowStart.end() - 1);
    map<tuple<int, double, double>, int> classes;
    constants.clear();
    auto add = [&](int s, int t) {
        const int i = order[s], j = order[t];
        const double ri = radius[i], rj = radius[j];
        const bool arc = (role[j] == DEMContactForce::Boundary);
        const double rstar = (arc ? demArcRadius(ri, arcs[9 * (size_t) j]) : ri * rj / (ri + rj));
        const double invm = invMass[i] + invMass[j];
        const double mstar = (invm > 0.0 ? 1.0 / invm : 0.0);
        const int types = type[i] * numTypes + type[j];
        auto found = classes.emplace(make_tuple(types, rstar, mstar), (int) constants.size());
        if (found.second) {
            // The factors of the pair formulas that depend on the pair alone, in the formulas' order.
            const Pair& par = pairs[types];
            PairConstants c;
            c.k = demPairStiffness(normalLaw, par.eStar, par.kn, rstar);
            c.damping = demPairDamping(normalLaw, par.damping, c.k, mstar);
            c.mu = par.mu;
            c.gammaM = par.gammaT * mstar;
            c.rollingR = par.muR * rstar;
            c.rstar = rstar;
            constants.push_back(c);
        }
        entries[next[s]++] = Entry{t, found.first->second};
    };
    for (const auto& p : mediaPairs)
        add(p.first, p.second);
    for (int s = 0; s < numParticles; s++)
        mediaEnd[s] = next[s];
    for (const auto& p : boundaryPairs)
        add(p.first, p.second);
    // Rows split among the team in ranges of about equal numbers of entries; the buffer of a range
    // spans its rows and every partner of them.
    ranges.resize(numThreads);
    const long long total = rowStart[numParticles];
    int row = 0;
    for (int t = 0; t < numThreads; t++) {
        Range& r = ranges[t];
        r.rowBegin = row;
        if (t == numThreads - 1)
            row = numParticles;
        else
            while (row < numParticles && (long long) rowStart[row] * numThreads < total * (t + 1))
                row++;
        r.rowEnd = row;
        r.bufferBegin = r.rowBegin;
        r.bufferEnd = r.rowEnd;
        for (int e = rowStart[r.rowBegin]; e < rowStart[r.rowEnd]; e++) {
            r.bufferBegin = min(r.bufferBegin, entries[e].j);
            r.bufferEnd = max(r.bufferEnd, entries[e].j + 1);
        }
        threadForces[t].resize(3 * (size_t) (r.bufferEnd - r.bufferBegin));
    }
    listValid = true;
}

namespace {

/** Contacts gathered for the batched square roots and divisions of computeRows. */
const int Batch = 64;

/**
 * For the media pairs k < n (arc[k] false): the distance d = sqrt(d2), the unit normal (dx, dy) / d
 * and the overlap rsum - d; the arc pairs come with theirs. Then for every k, where root (root2) is
 * given, sqrt(overlap) (its square root). The loops vectorise; sqrt and the division are correctly
 * rounded, so the values are those of the scalar formulas.
 */
void batchRoots(int n, const bool* __restrict__ arc, const double* __restrict__ dx, const double* __restrict__ dy,
                const double* __restrict__ d2, const double* __restrict__ rsum, double* __restrict__ nx,
                double* __restrict__ ny, double* __restrict__ delta, double* __restrict__ root,
                double* __restrict__ root2) {
    for (int k = 0; k < n; k++) {
        const double d = sqrt(d2[k]);
        if (!arc[k]) {
            nx[k] = dx[k] / d;
            ny[k] = dy[k] / d;
            delta[k] = rsum[k] - d;
        }
    }
    if (root != nullptr)
        for (int k = 0; k < n; k++)
            root[k] = sqrt(delta[k]);
    if (root2 != nullptr)
        for (int k = 0; k < n; k++)
            root2[k] = sqrt(root[k]);
}

} // namespace

void ReferenceCalcDEMContactForceKernel::computeRows(int thread) {
    const Range& range = ranges[thread];
    vector<double>& buffer = threadForces[thread];
    fill(buffer.begin(), buffer.end(), 0.0);
    double* force = buffer.data() - 3 * (ptrdiff_t) range.bufferBegin; // force + 3 s: particle s
    vector<BoundaryContact>& contacts = threadContacts[thread];
    contacts.clear();
    double energy = 0.0, worstOverlap = 0.0;
    const double cutoff2 = cutoff * cutoff;
    const bool linear = (normalLaw == DEMContactForce::Linear);
    const bool rolling = (rollingLaw == DEMContactForce::RollingConstant);
    const Particle* P = particles.data();
    // The overlapping pairs are collected in batches; the square roots and divisions of a batch run
    // in one loop that the compiler vectorises (correctly rounded, so the values are those of scalar
    // code); then each pair's force is computed and accumulated in list order.
    int bi[Batch], bj[Batch], be[Batch];
    bool barc[Batch];
    double bdx[Batch], bdy[Batch], bd2[Batch], brsum[Batch], bvx[Batch], bvy[Batch], bcx[Batch], bcy[Batch];
    double bnx[Batch], bny[Batch], bdelta[Batch], broot[Batch], broot2[Batch];
    int n = 0;
    auto flush = [&]() {
        const int count = n;
        batchRoots(count, barc, bdx, bdy, bd2, brsum, bnx, bny, bdelta, linear ? nullptr : broot,
                   normalLaw == DEMContactForce::HertzTsuji ? broot2 : nullptr);
        for (int k = 0; k < count; k++) {
            const int i = bi[k], j = bj[k], e = be[k];
            const bool boundary = barc[k];
            const Particle& pi = P[i];
            const Particle& pj = P[j];
            const double ri = pi.r, rj = pj.r, wi = pi.w, wj = pj.w;
            const PairConstants& par = constants[entries[e].c];
            const double nx = bnx[k], ny = bny[k], tx = -ny, ty = nx;
            const double delta = bdelta[k];
            worstOverlap = max(worstOverlap, delta / (boundary ? ri : min(ri, rj)));
            // lever arms to the contact point: a boundary arc's velocity there is (bvx, bvy)
            const double ai = ri - 0.5 * delta, aj = (boundary ? 0.0 : rj - 0.5 * delta);
            const double spin = ai * wi + aj * wj;
            const double ux = pi.vx - bvx[k] - spin * tx, uy = pi.vy - bvy[k] - spin * ty;
            const double un = ux * nx + uy * ny, ut = ux * tx + uy * ty;
            const double sqrtDelta = (linear ? 0.0 : broot[k]);
            const double rootSqrtDelta = (normalLaw == DEMContactForce::HertzTsuji ? broot2[k] : 0.0);
            const double elastic = demElasticForce(normalLaw, par.k, delta, sqrtDelta);
            const double damping = demDampingForce(normalLaw, par.damping, sqrtDelta, rootSqrtDelta, un);
            const double pairEnergy = demElasticEnergy(normalLaw, par.k, delta, elastic);
            const double fn = demNormalForce(elastic, damping);
            const double ft = demTangentialForce(tangentialLaw, par.mu, par.gammaM, fn, ut);
            // The external CustomNonbondedForce supplies the elastic term of media pairs in split mode.
            const bool split = (!boundary && !includeElastic);
            const double fnApplied = (split ? fn - elastic : fn);
            if (!split)
                energy += pairEnergy;
            const double fx = fnApplied * nx + ft * tx, fy = fnApplied * ny + ft * ty;
            // torque on j: about its centre, or for an arc the moment about P_j of the force at the
            // contact point (bcx, bcy relative to P_j)
            double mi = -ai * ft, mj = (boundary ? -(bcx[k] * fy - bcy[k] * fx) : -aj * ft);
            if (rolling && wi != wj) {
                const double mr = demRollingTorque(rollingLaw, par.rollingR, fn, wi, wj);
                mi += mr;
                mj -= mr;
            }
            double* fi = force + 3 * (ptrdiff_t) i;
            double* fj = force + 3 * (ptrdiff_t) j;
            fi[0] += fx;
            fi[1] += fy;
            fi[2] += mi;
            fj[0] -= fx;
            fj[1] -= fy;
            fj[2] += mj;
            if (boundary && wantContacts)
                contacts.push_back(BoundaryContact{order[i], order[j], fn, ft, un, ut, nx, ny, delta});
        }
        n = 0;
    };
    // One overlapping media pair (i, j) of list entry e into the batch: the separation (dx, dy) of
    // the centres, its square d2, the radius sum and j's velocity.
    auto append = [&](int i, int j, int e, double dx, double dy, double d2, double rsum, double vx, double vy) {
        bi[n] = i;
        bj[n] = j;
        be[n] = e;
        barc[n] = false;
        bdx[n] = dx;
        bdy[n] = dy;
        bd2[n] = d2;
        brsum[n] = rsum;
        bvx[n] = vx;
        bvy[n] = vy;
        if (++n == Batch)
            flush();
    };
    // One touching boundary arc j of medium i: the contact normal, the overlap, the contact point
    // (cx, cy) relative to P_j and the body's velocity there.
    auto appendArc = [&](int i, int j, int e, double nx, double ny, double delta, double cx, double cy,
                         double vx, double vy) {
        bi[n] = i;
        bj[n] = j;
        be[n] = e;
        barc[n] = true;
        bd2[n] = 1.0;
        bnx[n] = nx;
        bny[n] = ny;
        bdelta[n] = delta;
        bcx[n] = cx;
        bcy[n] = cy;
        bvx[n] = vx;
        bvy[n] = vy;
        if (++n == Batch)
            flush();
    };
    for (int i = range.rowBegin; i < range.rowEnd; i++) {
        const Particle pi = P[i];
        const int mediaLast = mediaEnd[i], last = rowStart[i + 1];
        for (int e = rowStart[i]; e < mediaLast; e++) {
            const int j = entries[e].j;
            const Particle& pj = P[j];
            const double dx = pi.x - pj.x, dy = pi.y - pj.y;
            const double d2 = dx * dx + dy * dy, rsum = pi.r + pj.r;
            // within the cutoff (between stored positions) and overlapping
            if (d2 >= cutoff2 || d2 >= rsum * rsum || d2 == 0.0)
                continue;
            append(i, j, e, dx, dy, d2, rsum, pj.vx, pj.vy);
        }
        for (int e = mediaLast; e < last; e++) {
            const int j = entries[e].j;
            const Particle& pj = P[j];
            const double ux = pi.x - pj.x, uy = pi.y - pj.y;
            if (ux * ux + uy * uy >= cutoff2)
                continue;
            double nbx = boundaryNormalX[j], nby = boundaryNormalY[j];
            const int slot = boundarySlot[j];
            if (slot >= 0) {
                double c = cosAngle[slot], sn = sinAngle[slot];
                double x = c * nbx - sn * nby, y = sn * nbx + c * nby;
                nbx = x;
                nby = y;
            }
            double delta, nx, ny;
            const double* a = &boundaryArc[9 * (size_t) j];
            if (!demArcContact(ux, uy, nbx, nby, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], pi.r,
                               &delta, &nx, &ny))
                continue;
            // the contact point x_i - a_i N relative to P_j, and the body's velocity there
            const double ai = pi.r - 0.5 * delta;
            const double cx = ux - ai * nx, cy = uy - ai * ny;
            appendArc(i, j, e, nx, ny, delta, cx, cy, pj.vx - pj.w * cy, pj.vy + pj.w * cx);
        }
    }
    flush();
    threadEnergy[thread] = energy;
    threadOverlap[thread] = worstOverlap;
}

void ReferenceCalcDEMContactForceKernel::getStepMaxOverlapFractions(ContextImpl& context, vector<double>& fractions) {
    fractions.swap(stepOverlap);
    stepOverlap.clear();
    overlapOrigin = context.getStepCount();
}

double ReferenceCalcDEMContactForceKernel::execute(ContextImpl& context, bool includeForces, bool includeEnergy) {
    if (numParticles == 0)
        return 0.0;
    const vector<Vec3>& pos = extractPositions(context);
    const vector<Vec3>& vel = extractVelocities(context);
    for (size_t k = 0; k < rotatingBodies.size(); k++) {
        double angle = context.getParameter(DEMContactForce::bodyAngleParameter(rotatingBodies[k]));
        cosAngle[k] = cos(angle);
        sinAngle[k] = sin(angle);
    }
    const double sampleTime = context.getParameter(DEMContactForce::sampleTimeParameter());
    wantContacts = (sampleTime != lastSampleTime);
    auto runTeam = [&](const function<void(int)>& f) {
        if (team)
            team->run(f);
        else
            f(0);
    };
    bool rebuild = !listValid;
    if (!rebuild) {
        runTeam([&](int thread) { threadMoved[thread] = gather(thread, pos, vel); });
        for (int t = 0; t < numThreads; t++)
            rebuild |= (threadMoved[t] != 0);
    }
    if (rebuild)
        buildList(pos, vel);
    vector<Vec3>& forces = extractForces(context);
    runTeam([&](int range) { computeRows(range); });
    if (includeForces) {
        // the overlap record: this evaluation's largest overlap into the element of its step
        const long long step = min((long long) DEMContactForce::MaxOverlapRecordSteps - 1,
                                   max(0LL, context.getStepCount() - overlapOrigin));
        if ((size_t) step >= stepOverlap.size())
            stepOverlap.resize(step + 1, 0.0);
        stepOverlap[step] = max(stepOverlap[step], *max_element(threadOverlap.begin(), threadOverlap.end()));
    }
    if (includeForces)
        runTeam([&](int range) {
            // Sum the buffers that cover each particle of this range's rows, in range order.
            for (int s = ranges[range].rowBegin; s < ranges[range].rowEnd; s++) {
                double f[3] = {0.0, 0.0, 0.0};
                for (int t = 0; t < numThreads; t++) {
                    const Range& r = ranges[t];
                    if (s >= r.bufferBegin && s < r.bufferEnd) {
                        const double* b = &threadForces[t][3 * (size_t) (s - r.bufferBegin)];
                        f[0] += b[0];
                        f[1] += b[1];
                        f[2] += b[2];
                    }
                }
                Vec3& out = forces[order[s]];
                out[0] += f[0];
                out[1] += f[1];
                out[2] += f[2];
            }
        });
    if (wantContacts)
        sample(sampleTime);
    double energy = 0.0;
    if (includeEnergy)
        for (int t = 0; t < numThreads; t++)
            energy += threadEnergy[t];
    return energy;
}

void ReferenceCalcDEMContactForceKernel::sample(double time) {
    const double dt = (hasSampled ? time - lastSampleTime : 0.0);
    vector<BoundaryContact> current;
    for (int t = 0; t < numThreads; t++)
        current.insert(current.end(), threadContacts[t].begin(), threadContacts[t].end());
    // One contact per (medium, body): the pairs of a key together, in order of the pseudo-particle.
    sort(current.begin(), current.end(), [this](const BoundaryContact& a, const BoundaryContact& b) {
        return make_tuple(a.medium, body[a.boundary], a.boundary) < make_tuple(b.medium, body[b.boundary], b.boundary);
    });
    // Merge the contacts of this sample with the sorted open ones: open contacts without a pair
    // now close (an event), keys without an open contact open, the others go on.
    vector<pair<pair<int, int>, OpenContact> > next;
    next.reserve(current.size());
    size_t open = 0;
    auto close = [&](const pair<pair<int, int>, OpenContact>& entry) {
        const OpenContact& c = entry.second;
        double record[DEMContactForce::NumEventFields] = {(double) segment[c.boundary], (double) entry.first.second,
                (double) entry.first.first, c.tStart, c.nSteps * dt, c.vn, c.vt, c.fMax, c.deltaMax, c.wn, c.wt};
        events.insert(events.end(), record, record + DEMContactForce::NumEventFields);
    };
    for (size_t first = 0, last; first < current.size(); first = last) {
        const pair<int, int> key(current[first].medium, body[current[first].boundary]);
        // the key's pairs: summed normal force vector, normal and slip power, largest overlap, and
        // the pair of first touch (largest normal force, the first of equal ones)
        double fx = 0.0, fy = 0.0, powerN = 0.0, powerT = 0.0, delta = 0.0;
        size_t touch = first;
        for (last = first; last < current.size() && current[last].medium == key.first &&
                body[current[last].boundary] == key.second; last++) {
            const BoundaryContact& b = current[last];
            fx += b.fn * b.nx;
            fy += b.fn * b.ny;
            powerN += b.fn * (-b.un);
            powerT += fabs(b.ft * b.ut);
            delta = max(delta, b.delta);
            if (b.fn > current[touch].fn)
                touch = last;
        }
        const double fn = sqrt(fx * fx + fy * fy);
        while (open < openContacts.size() && openContacts[open].first < key)
            close(openContacts[open++]);
        if (open < openContacts.size() && openContacts[open].first == key) {
            OpenContact c = openContacts[open++].second;
            c.fMax = max(c.fMax, fn);
            c.deltaMax = max(c.deltaMax, delta);
            c.wn += powerN * dt;
            c.wt += powerT * dt;
            c.nSteps += 1;
            next.emplace_back(key, c);
        }
        else {
            const BoundaryContact& b = current[touch];
            next.emplace_back(key, OpenContact{b.boundary, time, -b.un, b.ut, fn, delta, 0.0, 0.0, 1});
        }
    }
    while (open < openContacts.size())
        close(openContacts[open++]);
    openContacts.swap(next);
    lastSampleTime = time;
    hasSampled = true;
}

void ReferenceCalcDEMContactForceKernel::drainEvents(ContextImpl& context, vector<double>& out) {
    out.insert(out.end(), events.begin(), events.end());
    events.clear();
}

void ReferenceCalcDEMContactForceKernel::getContactState(ContextImpl& context, vector<double>& state) {
    state.clear();
    state.push_back(lastSampleTime);
    state.push_back(hasSampled ? 1.0 : 0.0);
    for (const auto& entry : openContacts) {
        const OpenContact& c = entry.second;
        double record[DEMContactForce::NumContactStateFields] = {(double) entry.first.first, (double) c.boundary,
                c.tStart, c.vn, c.vt, c.fMax, c.deltaMax, c.wn, c.wt, (double) c.nSteps};
        state.insert(state.end(), record, record + DEMContactForce::NumContactStateFields);
    }
}

void ReferenceCalcDEMContactForceKernel::setContactState(ContextImpl& context, const vector<double>& state) {
    const int header = DEMContactForce::NumContactStateHeader, fields = DEMContactForce::NumContactStateFields;
    if (state.size() < (size_t) header || (state.size() - header) % fields != 0)
        throw OpenMMException("DEMContactForce.setContactState: state has " + to_string(state.size()) +
                              " values; it must be the vector returned by getContactState");
    vector<pair<pair<int, int>, OpenContact> > restored;
    for (size_t k = header; k < state.size(); k += fields) {
        int i = (int) state[k], j = (int) state[k + 1];
        if (i < 0 || i >= numParticles || j < 0 || j >= numParticles || role[j] != DEMContactForce::Boundary)
            throw OpenMMException("DEMContactForce.setContactState: contact (" + to_string(i) + ", " + to_string(j) +
                                  ") is not a (medium, boundary) pair of this System");
        restored.emplace_back(make_pair(i, body[j]), OpenContact{j, state[k + 2], state[k + 3], state[k + 4], state[k + 5],
                                                                 state[k + 6], state[k + 7], state[k + 8], (int) state[k + 9]});
    }
    // sorted by key, a repeated (medium, body) keeping its last record
    stable_sort(restored.begin(), restored.end(),
                [](const pair<pair<int, int>, OpenContact>& a, const pair<pair<int, int>, OpenContact>& b) {
                    return a.first < b.first;
                });
    vector<pair<pair<int, int>, OpenContact> > unique;
    for (const auto& entry : restored) {
        if (!unique.empty() && unique.back().first == entry.first)
            unique.back() = entry;
        else
            unique.push_back(entry);
    }
    restored.swap(unique);
    openContacts.swap(restored);
    lastSampleTime = state[0];
    hasSampled = (state[1] != 0.0);
}
