#ifndef VIBRO_OPENMM_REFERENCE_DEM_KERNELS_H_
#define VIBRO_OPENMM_REFERENCE_DEM_KERNELS_H_

#include "VibroOpenMMKernels.h"
#include "openmm/Vec3.h"
#include "ReferenceDEMThreads.h"
#include <map>
#include <memory>
#include <utility>
#include <vector>

namespace VibroOpenMM {

/**
 * Reference/CPU implementation of CalcDEMContactForceKernel, in double precision.
 *
 * Neighbour search: a Verlet list of the pairs closer than cutoff + skin (skin = SkinFraction x
 * cutoff), found with a 2-D cell list (O(N)) and rebuilt only when some particle has moved more than
 * skin/2 since the last build (then every pair closer than the cutoff is in the list). Each list entry
 * is a (medium, other) pair stored in the medium's row, media partners first, with an index into a
 * table of the pair constants (stiffness, damping and friction coefficients from the types, radii
 * and masses), so the pair loop does no division except the normal's.
 *
 * Particles are gathered at every evaluation into an array in cell order (the order of the last
 * build). The rows are split into one contiguous range per member of the Context's DEMThreadTeam (1
 * on the Reference platform, the CPU platform's thread count on CPU) of about equal numbers of
 * entries, each a task of the team (run by whichever member claims it); a range accumulates into its
 * own force buffer over the index range its rows touch, and the buffers are summed in range order,
 * so results are reproducible for a given thread count.
 */
class ReferenceCalcDEMContactForceKernel : public CalcDEMContactForceKernel {
public:
    /**
     * @param team  the Context's thread team (NULL: compute in the calling thread)
     */
    ReferenceCalcDEMContactForceKernel(std::string name, const OpenMM::Platform& platform, std::shared_ptr<DEMThreadTeam> team);
    void initialize(const OpenMM::System& system, const DEMContactForce& force);
    double execute(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy);
    void copyParametersToContext(OpenMM::ContextImpl& context, const DEMContactForce& force);
    void drainEvents(OpenMM::ContextImpl& context, std::vector<double>& events);
    void getContactState(OpenMM::ContextImpl& context, std::vector<double>& state);
    void setContactState(OpenMM::ContextImpl& context, const std::vector<double>& state);
    void getStepMaxOverlapFractions(OpenMM::ContextImpl& context, std::vector<double>& fractions);
    /** The per-pair quantities of one boundary pair in contact that enter the event statistics. */
    struct BoundaryContact {
        int medium, boundary;
        double fn, ft, un, ut, nx, ny, delta;
    };
    /**
     * An open contact of a medium with a body surface (docs/model.md section 7); boundary is the
     * pseudo-particle of first touch, which names the event's segment.
     */
    struct OpenContact {
        int boundary;
        double tStart, vn, vt, fMax, deltaMax, wn, wt;
        int nSteps;
    };
    /** Fraction of the cutoff added as the Verlet list's skin. */
    static constexpr double SkinFraction = 0.1;
private:
    struct Pair {
        double eStar, damping, kn, mu, gammaT, muR;
    };
    /** A particle in cell order, as the pair loop reads it (positions mm, velocities mm/ms, rad/ms). */
    struct Particle {
        double x, y, vx, vy, w, r;
    };
    /** Constants of a class of pairs (same types, reduced radius and mass); see buildList. */
    struct PairConstants {
        double k, damping, mu, gammaM, rollingR, rstar;
    };
    /** A list entry: the partner (cell-order index) and its pair constants (index into constants). */
    struct Entry {
        int j, c;
    };
    /** One task of the team: rows [rowBegin, rowEnd), force buffer over [bufferBegin, bufferEnd). */
    struct Range {
        int rowBegin, rowEnd, bufferBegin, bufferEnd;
    };
    void readParameters(const DEMContactForce& force);
    /** Gather positions and velocities into cell order; true if a particle moved more than skin/2. */
    bool gather(int thread, const std::vector<OpenMM::Vec3>& pos, const std::vector<OpenMM::Vec3>& vel);
    /** Sort the particles into cells and rebuild the Verlet list from the context's positions. */
    void buildList(const std::vector<OpenMM::Vec3>& pos, const std::vector<OpenMM::Vec3>& vel);
    void computeRows(int thread);
    void sample(double time);
    int numParticles, numTypes, numThreads;
    int normalLaw, tangentialLaw, rollingLaw;
    bool includeElastic;
    double cutoff;
    std::vector<double> radius, invMass, normalX, normalY, arcs; // arcs: 9 per particle (setBoundaryArc)
    std::vector<int> type, role, body, segment, rotationSlot;
    std::vector<int> rotatingBodies;
    std::vector<Pair> pairs;
    std::vector<double> cosAngle, sinAngle;
    // Verlet list, in cell order (index s; order[s] is the System index)
    bool listValid;
    double skin;
    std::vector<int> order;
    std::vector<Particle> particles;
    std::vector<double> buildX, buildY;       // positions at the last build
    std::vector<int> rowStart, mediaEnd;      // row s: entries [rowStart[s], rowStart[s+1]), media before mediaEnd[s]
    std::vector<Entry> entries;
    std::vector<PairConstants> constants;
    std::vector<char> boundaryOf;             // cell order: 1 for boundary pseudo-particles
    std::vector<double> boundaryNormalX, boundaryNormalY, boundaryArc; // boundaryArc: 9 per particle
    std::vector<int> boundarySlot;
    std::vector<Range> ranges;
    // per-range outputs
    std::shared_ptr<DEMThreadTeam> team;
    std::vector<std::vector<double> > threadForces; // 3 per particle of the range's buffer range
    std::vector<double> threadEnergy;
    std::vector<double> threadOverlap;              // largest overlap / smaller radius of the range
    std::vector<char> threadMoved;
    std::vector<std::vector<BoundaryContact> > threadContacts;
    bool wantContacts;
    // overlap record (DEMContactForce::getStepMaxOverlapFractions): element k, the largest
    // threadOverlap of the evaluations with forces at step count overlapOrigin + k
    std::vector<double> stepOverlap;
    long long overlapOrigin;
    // events
    std::vector<std::pair<std::pair<int, int>, OpenContact> > openContacts; // sorted by key (medium, body)
    std::vector<double> events;
    double lastSampleTime;
    bool hasSampled;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_REFERENCE_DEM_KERNELS_H_
